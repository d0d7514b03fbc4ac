"""``scannav train``: train SCAN with PPO on a course (paper §3, Algorithm 1).

A run folder ``<runs-dir>/<name>/`` holds config.json, TensorBoard events,
episodes.csv and atomic checkpoints (see :mod:`scannav.runs`). Checkpoints
carry the full env state (every drone, mover, RNG and the CSS table), so
``--resume`` continues bit-identically. Ctrl-C or SIGTERM saves a checkpoint
and exits cleanly.

Backends: ``--backend local`` (default) steps one vector env in this process;
``--backend ray`` runs ``--workers`` N rollout actors of ``--envs-per-worker`` K
envs each on a Ray cluster (``--address``) and the learner here, on
``--device``. See docs/scale.md.

Goal-conditioned SCAN (the navigator, issue 17): ``--goal-obs`` adds the
observation key ``goal`` (body-frame unit vector to the next waypoint plus its
distance, :mod:`scannav.env.goal`) and the networks take it before their
256-unit layer; ``--waypoint-spacing``, ``--goal-reach-radius``,
``--goal-noise`` and ``--goal-distance-noise`` set the
:class:`~scannav.env.goal.GoalConfig` (they need ``--goal-obs``), and with
``--course procgen`` ``--goal-anywhere-prob`` is the share of generated courses
with start and goal anywhere on the route and no H sign. The env
config, goal included, is saved in config.json and in every checkpoint, so
``--resume``, ``scannav eval``/``play``/``watch`` and ``scannav export`` find it.
``--frame-stack K`` (beyond the paper, whose SCAN sees one frame) makes the
observation the last K frames, newest first, so that moving walls and nets
show which way they move; it is saved in the env config likewise. With
``--init-from`` a single-frame source starts a K-frame run acting exactly as
the source (its first convolution reads the current frame, the older frames'
weights start at zero). ``--frame-delta`` (with ``--frame-stack``) feeds the
networks each older frame as its difference from the newest
(``NetworkConfig.frame_delta``): the same policies, but motion filters that
Adam trains at the rate of the others (``--frame-delta-gain G``: G times
that rate); exports take raw frames as before. ``--frame-stride S`` (with
``--frame-stack``) spaces the stacked frames S actions apart, so the same
network remembers (K-1)S actions back. ``--mover-aux C`` adds an
auxiliary head that predicts which way the moving wall or net in view moves
(privileged labels, :mod:`scannav.agent.mover_labels`), weighted C in the loss.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ._common import MODULES_HELP


def register(sub) -> None:
    """Add the ``train`` sub-command to the CLI."""
    t = sub.add_parser("train", help="train SCAN with PPO (paper §3)", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    t.add_argument("--course", default="static",
                   help="course to train on: static, dynamic, unknown, tiny, corridor, a YAML path, or procgen "
                        "(a generated course per episode, see the procgen options; default: static)")
    t.add_argument("--obs", default="rgbd", choices=["depth", "rgb", "rgbd"], help="observation mode (default: rgbd)")
    t.add_argument("--total-steps", type=int, default=1_000_000, help="env steps over all envs (default: 1e6)")
    t.add_argument("--envs", type=int, default=16, help="parallel envs in the native vector env (default: 16)")
    t.add_argument("--seed", type=int, default=0, help="seed of every generator (default: 0)")
    t.add_argument("--name", default=None, help="run name (default: <course>-<obs>-s<seed>)")
    t.add_argument("--runs-dir", default="runs", help="folder holding run folders (default: runs)")
    t.add_argument("--resume", action="store_true", help="continue the run <runs-dir>/<name> from its newest checkpoint")
    t.add_argument("--init-from", default=None, metavar="CHECKPOINT",
                   help="a fresh run starts from this checkpoint's networks (e.g. the generalist's for a navigator: "
                        "goal inputs added; or a navigator's for a goal-blind generalist: goal inputs folded in "
                        "as a target straight ahead; optimiser and counters start fresh)")
    t.add_argument("--start", default="CSS", choices=["D", "RSP", "CSS"],
                   help="start states: D (course start), RSP, CSS (RSP alternating with the worst subset; default)")
    t.add_argument("--rollout", default="horizon", choices=["horizon", "episode"],
                   help="horizon: T steps per env per update (default); episode: update at the end of each episode (paper)")
    t.add_argument("--horizon", type=int, default=128, help="T, steps per env per update in horizon mode (default: 128)")
    t.add_argument("--epochs", type=int, default=4, help="PPO epochs per update (default: 4)")
    t.add_argument("--minibatches", type=int, default=4, help="minibatches per epoch (default: 4)")
    t.add_argument("--lr", type=float, default=3e-4, help="Adam learning rate (default: 3e-4)")
    t.add_argument("--anneal-lr", action="store_true",
                   help="anneal the learning rate linearly from --lr to 0 at --total-steps (as CleanRL): a "
                        "fine-tune that ends on a settled policy; a resume must pass the run's --total-steps to "
                        "keep the schedule")
    t.add_argument("--mover-aux", type=float, default=None, metavar="C",
                   help="add an auxiliary head to the policy that predicts which way the moving wall or net filling "
                        "most of the view moves (body frame, privileged labels, never an input) and C x its squared "
                        "error to the PPO loss, so the trunk learns to see motion (use with --frame-stack; default: off)")
    t.add_argument("--mover-aux-range", type=float, default=None, metavar="M",
                   help="with --mover-aux: label only states within M metres of the surface of the mover in view "
                        "(default: 5)")
    t.add_argument("--imitate", type=float, default=0.0, metavar="C",
                   help="add C x ||mean action - privileged route follower's action||^2 to the PPO loss, the "
                        "follower queried at every state the policy visits (DAgger-style labels, never executed; "
                        "the policy still sees RGB-D only); default 0: the paper's PPO")
    t.add_argument("--imitate-when", choices=("always", "unsafe"), default=None,
                   help="always (default): every label counts; unsafe: only where the policy's own action, held "
                        "for 3 actions, would come within the onboard collision distance (the teacher intervenes)")
    t.add_argument("--imitate-label", choices=("route", "nearest-safe"), default=None,
                   help="route (default): the route follower's action; nearest-safe: where the policy's action is "
                        "unsafe, the safe action nearest to it that makes progress along the route (keeps the "
                        "policy's own choice of opening; implies --imitate-when unsafe)")
    t.add_argument("--imitate-stall", type=float, default=0.0, metavar="M",
                   help="with --imitate-label nearest-safe: also label where the policy's action is safe but, held "
                        "for 3 actions, gains less than M metres along the route while the nearest-safe action "
                        "gains at least 2M (cures hovering where the way on is open; default 0: off)")
    t.add_argument("--imitate-movers", choices=("known", "either"), default=None,
                   help="with --imitate-when unsafe or --imitate-label nearest-safe: known (default): the teacher "
                        "judges safety with the movers' true directions; either: an action is safe only if it "
                        "stays clear whichever way the moving walls and nets go (one frame does not show it)")
    t.add_argument("--imitate-mover-zone", type=float, default=0.0, metavar="M",
                   help="with --imitate-when unsafe or --imitate-label nearest-safe: also label every state within M "
                        "metres of the box a moving wall or net sweeps, with the mover-aware route follower's action "
                        "(stop in front, wait for the gap, go; default 0: off)")
    t.add_argument("--imitate-mover-zone-label", choices=("follower", "hold"), default=None,
                   help="with --imitate-mover-zone: follower (default): label every state in the zone with the "
                        "follower's action; hold: only where the follower holds position, as gas -1 and no climb "
                        "with the policy's own rotation (elsewhere in the zone the unsafe test applies)")
    t.add_argument("--imitate-replay", type=int, default=0, metavar="N",
                   help="keep the labelled states of past rollouts, up to N (oldest dropped first), and have each "
                        "minibatch also regress the policy on a sample of them (DAgger's aggregated data set; "
                        "not checkpointed: a resumed run refills it; default 0: off)")
    t.add_argument("--imitate-replay-batch", type=int, default=None, metavar="B",
                   help="with --imitate-replay: replayed states per minibatch (default: 64)")
    t.add_argument("--imitate-replay-coef", type=float, default=None, metavar="W",
                   help="with --imitate-replay: the replayed term's weight relative to --imitate (default: 1)")
    t.add_argument("--imitate-decay-steps", type=int, default=0, metavar="N",
                   help="let the --imitate weight fall linearly to 0 over N env steps (default 0: constant)")
    t.add_argument("--gamma", type=float, default=0.99, help="discount γ (default: 0.99)")
    t.add_argument("--gae-lambda", type=float, default=0.95, help="GAE λ (default: 0.95)")
    t.add_argument("--clip", type=float, default=0.2, help="clip ε of the surrogate (default: 0.2, paper)")
    t.add_argument("--kl-target", type=float, default=0.01, help="d_targ of the adaptive KL penalty (default: 0.01)")
    t.add_argument("--ent-coef", type=float, default=1e-3, help="c2, entropy bonus weight (default: 1e-3)")
    t.add_argument("--vf-coef", type=float, default=0.5, help="c1, value loss weight (default: 0.5)")
    t.add_argument("--checkpoint-every", type=int, default=10, help="checkpoint every K updates (default: 10)")
    t.add_argument("--threads", type=int, default=None,
                   help="torch threads (default: 2; with --resume: the run's own, and a given value overrides it, "
                        "e.g. when a run sharing the cores has stopped; float rounding then differs from an "
                        "uninterrupted run)")
    t.add_argument("--bf16", choices=("auto", "on", "off"), default="off",
                   help="bfloat16 autocast of the conv trunks while training (default: off; auto = where the CPU has native bf16)")
    t.add_argument("--max-steps", type=int, default=None, help="episode step limit (default: from the route length)")
    t.add_argument("--frame-stack", type=int, default=None, metavar="K",
                   help="observe the last K frames (1-4), newest first: rgb 3K channels, depth K, so the policy can "
                        "see which way walls and nets move (default: 1, the paper's single frame; beyond the paper)")
    t.add_argument("--frame-stride", type=int, default=None, metavar="S",
                   help="with --frame-stack K >= 2: the stacked frames are S actions apart (1-8), the frames 0, S, "
                        "..., (K-1)S actions ago, so the policy remembers a wall that slid out of view "
                        "(default: 1, consecutive frames; beyond the paper)")
    t.add_argument("--frame-delta", action="store_true",
                   help="with --frame-stack K >= 2: the networks read each older frame as its difference from the "
                        "newest (the same policies; the motion filters learn at the rate of the others)")
    t.add_argument("--frame-delta-gain", type=float, default=None, metavar="G",
                   help="with --frame-delta: the differences are multiplied by G, so Adam trains the motion "
                        "filters G times as fast as the other weights (default: 1)")
    n = t.add_argument_group("goal-conditioned SCAN (the navigator, beyond the paper)")
    n.add_argument("--goal-obs", action="store_true",
                   help="add the observation key 'goal': the body-frame unit vector to the next waypoint and its "
                        "distance (clipped to the camera range); the networks take it before their 256-unit layer")
    n.add_argument("--waypoint-spacing", type=float, default=None, metavar="M",
                   help="the waypoints are the course route resampled every M metres (default: 5)")
    n.add_argument("--waypoint-spacing-max", type=float, default=None, metavar="M",
                   help="each episode draws its spacing uniformly between --waypoint-spacing (default 5) and M "
                        "metres, so the policy follows dense and coarse plans alike (default: a fixed spacing)")
    n.add_argument("--goal-reach-radius", type=float, default=None, metavar="M",
                   help="the target advances to the next waypoint within M metres (default: 1)")
    n.add_argument("--goal-noise", type=float, default=None, metavar="STD",
                   help="std of Gaussian noise on each unit-vector entry (renormalised), and, unless "
                        "--goal-distance-noise is given, STD x the distance clip (10 m) in metres on the distance "
                        "(Aerial Gym's relative noise; default: 0, exact)")
    n.add_argument("--goal-distance-noise", type=float, default=None, metavar="M",
                   help="std of Gaussian noise on the distance in metres (default: --goal-noise x the distance clip)")
    t.add_argument("--no-progress", action="store_true", help="no progress bar (log lines instead)")
    t.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None,
                   help="learner device (default: auto = cuda where torch sees a GPU, else cpu; with --resume: the "
                        "run's own). Rollouts, checkpoints and export stay on the CPU")
    t.add_argument("--amp", choices=("off", "bf16", "fp16"), default=None,
                   help="autocast of a CUDA learner's update (default: off; ignored on the CPU)")
    r = t.add_argument_group("backend")
    r.add_argument("--backend", choices=("local", "ray"), default=None,
                   help="local: the envs in this process (default); ray: rollout workers as Ray actors "
                        "(pip install 'scannav[ray]'); with --resume: the run's own")
    r.add_argument("--workers", type=int, default=None, help="ray: rollout worker actors N (default: 2)")
    r.add_argument("--envs-per-worker", type=int, default=None,
                   help="ray: envs K in each worker's vector env (default: --envs / --workers)")
    r.add_argument("--address", default=None,
                   help="ray: cluster to join, auto or HOST:PORT (default: start a local Ray instance)")
    r.add_argument("--worker-cpus", type=float, default=None,
                   help="ray: CPUs each worker reserves, fractions allowed (default: 1)")
    r.add_argument("--worker-threads", type=int, default=None,
                   help="ray: torch/numba threads in each worker (default: 1)")
    g = t.add_argument_group("procgen (with --course procgen)")
    g.add_argument("--difficulty", type=float, default=0.5, help="difficulty in [0, 1] of generated courses, "
                   "the curriculum's start (default: 0.5)")
    g.add_argument("--curriculum", action="store_true", help="raise/lower the difficulty by success rate "
                   "(> 70%%: +0.05, < 60%%: -0.05, per 200 episodes)")
    g.add_argument("--pool", type=int, default=64, help="courses in the refreshed pool; 0 = a new course every "
                   "episode (default: 64)")
    g.add_argument("--refresh-every", type=int, default=16, help="finished episodes between replacing the "
                   "pool's oldest course (default: 16)")
    g.add_argument("--mix", default="", help="comma-separated fixed courses also flown, e.g. static,dynamic")
    g.add_argument("--mix-prob", type=float, default=0.0, help="share of episodes on the --mix courses (default: 0)")
    g.add_argument("--mix-mirror-prob", type=float, default=None, metavar="P",
                   help="share of the --mix episodes flown on the course's mirror image (y -> -y), so that its "
                        "turns cannot be learned by heart (default: 0)")
    g.add_argument("--recolor-prob", type=float, default=None, metavar="P",
                   help="share of courses, generated and --mix, flown repainted from a random palette of 1-4 colours "
                        "(the goal sign keeps its H), so that obstacles are learned from depth, not colour (default: 0)")
    g.add_argument("--hall-prob", type=float, default=None, metavar="P",
                   help="share of generated courses laid out as one hall, as the paper's static and dynamic courses "
                        "(one width, open junctions, no turns, stairs or corridors; default: 0)")
    g.add_argument("--door-prob", type=float, default=None, metavar="P",
                   help="share of the window walls whose opening on the route is a door down to the floor, a "
                        "doorway between rooms, and of corridors with a wall across them holding such a door (generated side-room "
                        "doors stay dead ends; default: 0)")
    g.add_argument("--topology-prob", type=float, default=None, metavar="P",
                   help="chance, before each obstacle module after the first, of an L-turn, U-turn or staircase, "
                        "scaled by (0.5 + difficulty) and capped at 0.9 (default: the generator's 0.35)")
    g.add_argument("--modules", default=None, metavar="LIST", help=MODULES_HELP)
    g.add_argument("--noise-dr", action="store_true", help="camera noise with parameters drawn per episode "
                   "(domain randomisation, paper §6.2)")
    g.add_argument("--course-seed", type=int, default=None, help="course stream seed, 0..9 (default: --seed)")
    g.add_argument("--goal-anywhere-prob", type=float, default=None, metavar="P",
                   help="share of generated courses cut to a random route section: start and goal anywhere, no H "
                        "sign, so that reaching a point is what is learned (needs --goal-obs; default: 0)")
    t.set_defaults(func=cmd_train)


def build_train_config(args):
    """TrainConfig from the CLI arguments."""
    import dataclasses

    from ..agent.config import PPOConfig, TrainConfig

    ppo = PPOConfig(rollout_mode=args.rollout, horizon_steps=args.horizon, update_epochs=args.epochs,
                    num_minibatches=args.minibatches, learning_rate=args.lr, anneal_lr=args.anneal_lr,
                    imitation_coef=args.imitate, imitation_decay_steps=args.imitate_decay_steps,
                    imitation_only_unsafe=args.imitate_when == "unsafe" or (
                        args.imitate_when is None and args.imitate_label == "nearest-safe"),
                    imitation_label=(args.imitate_label or "route").replace("-", "_"),
                    imitation_stall_gain_m=args.imitate_stall,
                    imitation_mover_worst_case=args.imitate_movers == "either",
                    imitation_mover_zone_m=args.imitate_mover_zone,
                    imitation_mover_zone_label=args.imitate_mover_zone_label or "follower",
                    imitation_replay_size=args.imitate_replay,
                    **({} if args.imitate_replay_batch is None else {"imitation_replay_batch": args.imitate_replay_batch}),
                    **({} if args.imitate_replay_coef is None else {"imitation_replay_coef": args.imitate_replay_coef}),
                    gamma=args.gamma,
                    gae_lambda=args.gae_lambda, clip_eps=args.clip, kl_target=args.kl_target,
                    ent_coef=args.ent_coef, vf_coef=args.vf_coef)
    extra, net = {}, {}
    gain = getattr(args, "frame_delta_gain", None)
    if gain is not None and not getattr(args, "frame_delta", False):
        raise ValueError("--frame-delta-gain needs --frame-delta (it scales the frame differences)")
    if getattr(args, "frame_delta", False):  # only when given: other runs' configs stay exactly as before
        if (getattr(args, "frame_stack", None) or 1) < 2:
            raise ValueError("--frame-delta needs --frame-stack K with K >= 2 (it differences the older frames)")
        net.update(frame_delta=True, frame_delta_gain=1.0 if gain is None else gain)
    mover_aux, mover_range = getattr(args, "mover_aux", None), getattr(args, "mover_aux_range", None)
    if mover_range is not None and mover_aux is None:
        raise ValueError("--mover-aux-range needs --mover-aux C")
    if mover_aux is not None:
        if not mover_aux > 0:
            raise ValueError(f"--mover-aux must be a weight > 0, got {mover_aux}")
        if args.backend == "ray":
            raise ValueError("--mover-aux needs --backend local: the labels read the vector env's movers in the "
                             "learner's process, and Ray's rollout workers do not label their rollouts")
        net["mover_head"] = True
        try:
            ppo = dataclasses.replace(ppo, mover_aux_coef=mover_aux,
                                      **({} if mover_range is None else {"mover_aux_range_m": mover_range}))
        except ValueError as e:
            raise ValueError(f"--mover-aux-range: {e}") from e
    if net:
        from ..agent.config import NetworkConfig

        try:
            extra["network"] = NetworkConfig(**net)
        except ValueError as e:
            raise ValueError(f"--frame-delta-gain: {e}") from e
    return TrainConfig(seed=args.seed, total_env_steps=args.total_steps, bf16=args.bf16, **extra,
                       device=args.device or "auto", amp=args.amp or "off",
                       **({} if args.threads is None else {"torch_threads": args.threads}),
                       checkpoint_every_updates=args.checkpoint_every, ppo=ppo)


def build_procgen_config(args):
    """ProcgenEnvConfig from the CLI arguments (ValueError naming the bad option)."""
    from ..env.procgen_env import ProcgenEnvConfig

    mix = tuple(c for c in args.mix.split(",") if c)
    # Passed only when given, so that a procgen run without it is configured exactly as before the option existed.
    optional = {} if args.goal_anywhere_prob is None else {"goal_anywhere_prob": args.goal_anywhere_prob}
    if args.mix_mirror_prob is not None:
        optional["mix_mirror_prob"] = args.mix_mirror_prob
    if args.recolor_prob is not None:
        optional["recolor_prob"] = args.recolor_prob
    generator = {k: v for k, v in (("hall_prob", args.hall_prob), ("door_prob", args.door_prob),
                                   ("topology_prob", args.topology_prob)) if v is not None}
    if args.modules is not None:
        from ..world.procgen import parse_modules

        generator["modules"] = parse_modules(args.modules)
    if generator:
        from ..world.procgen import ProcgenConfig

        optional["generator"] = ProcgenConfig(**generator)
    return ProcgenEnvConfig(seed=args.seed if args.course_seed is None else args.course_seed,
                            difficulty=args.difficulty, pool_size=args.pool, refresh_every_episodes=args.refresh_every,
                            mix_courses=mix, mix_prob=args.mix_prob, curriculum=args.curriculum,
                            noise_randomisation=args.noise_dr, **optional)


GOAL_FLAGS = ("waypoint_spacing", "waypoint_spacing_max", "goal_reach_radius", "goal_noise", "goal_distance_noise")
"""The options that configure the goal observation (need ``--goal-obs``)."""


def build_env_config(args):
    """EnvConfig from the CLI arguments, the goal observation included (ValueError naming the bad option)."""
    import dataclasses

    from ..env.config import EnvConfig
    from ..env.goal import GoalConfig
    from ..env.starts import StartConfig

    given = [f"--{f.replace('_', '-')}" for f in GOAL_FLAGS if getattr(args, f, None) is not None]
    if given and not args.goal_obs:
        raise ValueError(f"{', '.join(given)} configure the goal observation: add --goal-obs")
    if getattr(args, "goal_anywhere_prob", None) is not None:
        if args.course != "procgen":
            raise ValueError("--goal-anywhere-prob needs --course procgen (it cuts generated courses)")
        if not args.goal_obs and args.goal_anywhere_prob > 0:
            raise ValueError("--goal-anywhere-prob: a course with its goal anywhere and no H sign needs --goal-obs "
                             "(the policy must be told where the goal is)")
    frames, stride = getattr(args, "frame_stack", None), getattr(args, "frame_stride", None)
    if stride is not None and (frames or 1) < 2:
        raise ValueError("--frame-stride needs --frame-stack K with K >= 2 (it spaces the stacked frames apart)")
    try:
        cfg = EnvConfig(obs_mode=args.obs, max_steps=args.max_steps, start=StartConfig(mode=args.start),
                        frame_stack=1 if frames is None else frames, frame_stride=1 if stride is None else stride)
    except ValueError as e:
        if "frame_stride" in str(e):
            raise ValueError(f"--frame-stride: {e}") from e
        if "frame_stack" in str(e):
            raise ValueError(f"--frame-stack: {e}") from e
        raise
    if not args.goal_obs:
        return cfg
    goal = GoalConfig()
    kw = {}
    if args.waypoint_spacing is not None:
        kw["waypoint_spacing_m"] = args.waypoint_spacing
    if getattr(args, "waypoint_spacing_max", None) is not None:
        kw["waypoint_spacing_max_m"] = args.waypoint_spacing_max
    if args.goal_reach_radius is not None:
        kw["reach_radius_m"] = args.goal_reach_radius
    if args.goal_noise is not None:
        kw["direction_noise_std"] = args.goal_noise
        if args.goal_distance_noise is None:  # relative: STD of the normalised distance, in metres
            kw["distance_noise_std_m"] = args.goal_noise * goal.distance_limit_m(cfg.world.camera.max_range_m)
    if args.goal_distance_noise is not None:
        kw["distance_noise_std_m"] = args.goal_distance_noise
    try:
        goal = dataclasses.replace(goal, **kw)
    except ValueError as e:
        raise ValueError(f"goal options: {e}") from e
    return dataclasses.replace(cfg, goal_obs=True, goal=goal)


def ray_options(args) -> dict:
    """The RayConfig fields given on the command line (None: not given)."""
    return {"workers": args.workers, "envs_per_worker": args.envs_per_worker, "address": args.address,
            "worker_cpus": args.worker_cpus, "worker_threads": args.worker_threads}


def build_ray_config(args):
    """RayConfig for a fresh ``--backend ray`` run (K defaults to --envs / --workers)."""
    from ..agent.config import RayConfig

    opts = {k: v for k, v in ray_options(args).items() if v is not None}
    workers = opts.pop("workers", 2)
    per = opts.pop("envs_per_worker", max(1, args.envs // workers))
    return RayConfig(workers=workers, envs_per_worker=per, **opts)


COURSE_STREAM_OPTIONS = {
    "mix_mirror_prob": "it mirrors the --mix courses",
    "recolor_prob": "it repaints the courses it draws",
    "hall_prob": "it lays out generated courses",
    "door_prob": "it shapes generated window walls",
    "topology_prob": "it lays out generated courses",
    "modules": "it picks generated courses' modules",
}
"""Options (argparse dests) that shape a procgen run's course stream, each with why it needs ``--course procgen``;
a fresh run's only, since ``--resume`` keeps the run's own stream."""


def _flag(dest: str) -> str:
    """The command-line flag of an argparse dest: ``hall_prob`` -> ``--hall-prob``."""
    return "--" + dest.replace("_", "-")


def cmd_train(args) -> int:
    from ..reproduce.train import check_new_run, new_trainer, resume_trainer, train_loop

    name = args.name or f"{Path(args.course).stem}-{args.obs}-s{args.seed}"
    run_dir = Path(args.runs_dir) / name
    if args.backend != "ray" and any(v is not None for v in ray_options(args).values()) and not args.resume:
        raise ValueError("--workers, --envs-per-worker, --address, --worker-cpus and --worker-threads need --backend ray")
    if args.resume:
        if args.goal_obs or any(getattr(args, f) is not None for f in GOAL_FLAGS + ("goal_anywhere_prob",)):
            raise ValueError("--goal-obs and the goal options belong to a fresh run; --resume keeps the run's own")
        if getattr(args, "mover_aux", None) is not None or getattr(args, "mover_aux_range", None) is not None:
            raise ValueError("--mover-aux and --mover-aux-range belong to a fresh run; --resume keeps the run's own")
        if getattr(args, "frame_stack", None) is not None or getattr(args, "frame_delta", False) or \
                getattr(args, "frame_delta_gain", None) is not None or getattr(args, "frame_stride", None) is not None:
            raise ValueError("--frame-stack, --frame-stride, --frame-delta and --frame-delta-gain belong to a fresh "
                             "run; --resume keeps the run's own (its env and network configs)")
        for dest in COURSE_STREAM_OPTIONS:
            if getattr(args, dest, None) is not None:
                raise ValueError(f"{_flag(dest)} belongs to a fresh run; --resume keeps the run's own course stream")
        if args.init_from is not None:
            raise ValueError("--init-from starts a fresh run; --resume continues the run's own checkpoints")
        if args.anneal_lr:
            raise ValueError("--anneal-lr belongs to a fresh run; --resume keeps the run's own learning-rate schedule")
        if (args.imitate or args.imitate_decay_steps or args.imitate_when or args.imitate_label or args.imitate_stall
                or args.imitate_movers or args.imitate_mover_zone or args.imitate_mover_zone_label
                or args.imitate_replay
                or args.imitate_replay_batch is not None or args.imitate_replay_coef is not None):
            raise ValueError("--imitate, --imitate-when, --imitate-label, --imitate-stall, --imitate-movers, "
                             "--imitate-mover-zone(-label), --imitate-replay(-batch, -coef) and --imitate-decay-steps "
                             "belong to a fresh run; --resume keeps the run's own")
        trainer = resume_trainer(run_dir, total_env_steps=args.total_steps, torch_threads=args.threads,
                                 device=args.device, amp=args.amp, backend=args.backend, ray_options=ray_options(args))
    else:
        check_new_run(run_dir)
        if args.imitate and args.backend == "ray":
            raise ValueError("--imitate needs --backend local: the teacher reads the vector env's poses in the "
                             "learner's process, and Ray's rollout workers do not label their rollouts")
        if (args.imitate_decay_steps or args.imitate_when or args.imitate_label or args.imitate_movers) \
                and not args.imitate:
            raise ValueError("--imitate-decay-steps, --imitate-when, --imitate-label and --imitate-movers need "
                             "--imitate C with C > 0")
        if args.imitate_movers == "either" and not (args.imitate_when == "unsafe"
                                                    or args.imitate_label == "nearest-safe"):
            raise ValueError("--imitate-movers either judges the policy's actions: it needs --imitate-when unsafe "
                             "or --imitate-label nearest-safe")
        if not (math.isfinite(args.imitate_mover_zone) and args.imitate_mover_zone >= 0):
            raise ValueError(f"--imitate-mover-zone must be a finite distance >= 0 metres, got {args.imitate_mover_zone}")
        if args.imitate_mover_zone and not (args.imitate_when == "unsafe" or args.imitate_label == "nearest-safe"):
            raise ValueError("--imitate-mover-zone adds labels in front of movers to the unsafe ones: it needs "
                             "--imitate C with --imitate-when unsafe or --imitate-label nearest-safe")
        if args.imitate_mover_zone_label and not args.imitate_mover_zone:
            raise ValueError("--imitate-mover-zone-label says what is labelled in front of movers: it needs "
                             "--imitate-mover-zone M with M > 0")
        if args.imitate_replay < 0:
            raise ValueError(f"--imitate-replay must be >= 0 states, got {args.imitate_replay}")
        if (args.imitate_replay or args.imitate_replay_batch is not None or args.imitate_replay_coef is not None) \
                and not args.imitate:
            raise ValueError("--imitate-replay, --imitate-replay-batch and --imitate-replay-coef need --imitate C "
                             "with C > 0 (they replay the teacher's labels)")
        if (args.imitate_replay_batch is not None or args.imitate_replay_coef is not None) and not args.imitate_replay:
            raise ValueError("--imitate-replay-batch and --imitate-replay-coef need --imitate-replay N with N > 0")
        if args.imitate_replay_batch is not None and args.imitate_replay_batch < 1:
            raise ValueError(f"--imitate-replay-batch must be >= 1, got {args.imitate_replay_batch}")
        if args.imitate_replay_coef is not None and not (math.isfinite(args.imitate_replay_coef)
                                                         and args.imitate_replay_coef >= 0):
            raise ValueError(f"--imitate-replay-coef must be a finite weight >= 0, got {args.imitate_replay_coef}")
        if args.imitate_stall < 0:
            raise ValueError(f"--imitate-stall must be >= 0 metres, got {args.imitate_stall}")
        if args.imitate_stall and args.imitate_label != "nearest-safe":
            raise ValueError("--imitate-stall needs --imitate-label nearest-safe (a stalled policy's label is the "
                             "nearest safe action that makes progress)")
        if args.imitate_label == "nearest-safe" and args.imitate_when == "always":
            raise ValueError("--imitate-label nearest-safe corrects unsafe actions only: it cannot be combined "
                             "with --imitate-when always")
        for dest, why in COURSE_STREAM_OPTIONS.items():
            if getattr(args, dest, None) is not None and args.course != "procgen":
                raise ValueError(f"{_flag(dest)} needs --course procgen ({why})")
        env_cfg = build_env_config(args)
        trainer = new_trainer(run_dir, args.course, args.envs, env_cfg, build_train_config(args),
                              build_procgen_config(args) if args.course == "procgen" else None,
                              ray_cfg=build_ray_config(args) if args.backend == "ray" else None,
                              init_from=args.init_from)
    return train_loop(trainer, run_dir, no_progress=args.no_progress)
