"""Learning after deployment: PPO on the steps the policy node flies (``scannav ros node --learn``).

Paper §3 and §6: because the collision signal comes from the onboard
detector, not from the simulator, SCAN "is capable of further learning after
deployment". This package is that learner. It needs no ROS: it hooks into
:attr:`scannav.ros.core.PolicyCore.listeners` (flown steps) and, through the
node, sees holds (:meth:`~scannav.ros.online.learner.OnlineLearner.on_command`).
One module per responsibility:

* :mod:`.config`: :class:`~.config.LearnerConfig` and the ``--learn``
  options of the node's parser (no torch, so the parser stays cheap);
* :mod:`.acting`: the node serves :class:`~.acting.SamplingPolicy`, which samples
  ``mean + std * noise`` and remembers each sample for PPO, the policy protocol
  (``act(obs) -> (3,)``) unchanged;
* :mod:`.rewards`: :class:`~.rewards.OnboardReward`, the named terms of
  :mod:`scannav.env.rewards` from odometry and the onboard detector only
  (area and goal only with a course);
* :mod:`.batch`: :class:`~.batch.Transition` and :func:`~.batch.build_batch`,
  the PPO batch with GAE bootstrapped across cut episodes;
* :mod:`.learner`: :class:`~.learner.OnlineLearner`, the niced background
  thread that never blocks the control loop, its on-policy bookkeeping,
  checkpoints in the training format, ``episodes.csv`` and ``online.csv``,
  and :func:`~.learner.learner_from_path`.

Importing this package imports none of them.
"""
