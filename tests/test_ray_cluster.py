"""The Ray backend on a simulated multi-node cluster (``ray.cluster_utils.Cluster``: a head and one added
node, each with 1 CPU) and on procgen courses: a short ``scannav`` training runs to its end with one
worker on each node. Its own module: the cluster replaces test_ray_backend.py's local instance."""

from __future__ import annotations

import numpy as np
import pytest
import ray
from ray.cluster_utils import Cluster

from scannav import runs
from scannav.agent.config import PPOConfig, RayConfig, TrainConfig
from scannav.env.config import EnvConfig
from scannav.env.procgen_env import STREAM_STRIDE, ProcgenEnvConfig
from scannav.reproduce.train import make_envs, new_trainer, train_loop

from ray_helpers import throwaway_token

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster():
    with throwaway_token():
        c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
        c.add_node(num_cpus=1)
        c.wait_for_nodes()
        ray.init(address=c.address)
        yield c
        ray.shutdown()
        c.shutdown()


def test_short_training_on_two_nodes_runs_to_its_end(cluster, tmp_path):
    assert len([n for n in ray.nodes() if n["Alive"]]) == 2
    cfg = TrainConfig(seed=1, total_env_steps=96, torch_threads=1, checkpoint_every_updates=1,
                      ppo=PPOConfig(horizon_steps=16, update_epochs=1, num_minibatches=2))
    run = tmp_path / "c"
    trainer = new_trainer(run, "tiny", 0, EnvConfig(obs_mode="depth"), cfg,
                          ray_cfg=RayConfig(workers=2, envs_per_worker=1, worker_cpus=1.0))
    nodes = {w["node_id"] for w in trainer.collector.worker_info}
    assert len(nodes) == 2, "SPREAD put both workers on one node"
    workers = list(trainer.collector.workers)
    assert train_loop(trainer, run, no_progress=True) == 0
    data = runs.load_checkpoint(runs.latest_checkpoint(run))
    assert data["counters"]["global_step"] == 96 and data["counters"]["update"] == 3
    assert len(data["extra"]["env_states"]) == 2
    assert all(w is None for w in trainer.collector.workers)
    for w in workers:  # shutdown stopped every worker
        with pytest.raises(ray.exceptions.RayActorError):
            ray.get(w.ready.remote(), timeout=60)


def test_procgen_workers_fly_their_own_courses_and_worker_0_the_local_ones(cluster):
    from scannav.agent.networks import ActorCritic
    from scannav.agent.ray_backend import RayRolloutCollector
    from scannav.agent.rollout import RolloutCollector
    import torch

    cfg = TrainConfig(seed=2, torch_threads=1, ppo=PPOConfig(horizon_steps=12))
    env_cfg, pcfg = EnvConfig(obs_mode="depth"), ProcgenEnvConfig(seed=3, pool_size=4)
    col = RayRolloutCollector("procgen", env_cfg, cfg, RayConfig(workers=2, envs_per_worker=1), procgen=pcfg)
    try:
        venv, save_fn, _ = make_envs("procgen", env_cfg, 1, pcfg)
        local = RolloutCollector(venv, cfg.reward_terms, cfg.ppo.gamma, False)
        torch.manual_seed(0)
        model = ActorCritic(venv.single_observation_space, venv.single_action_space, cfg.network)
        rl, rr = np.random.default_rng(4), np.random.default_rng(4)
        local.reset(9)
        col.reset(9)
        a, _ = local.collect(model, rl, 12)
        b, _ = col.collect(model, rr, 12)
        np.testing.assert_array_equal(a.obs["depth"][:, 0], b.obs["depth"][:, 0].numpy())
        np.testing.assert_array_equal(a.rewards[:, 0], b.rewards[:, 0])
        pools = [s["stream"]["pool"] for s in col.extra_state()["env_states"]]
        assert pools[0] == save_fn()["env_state"]["stream"]["pool"]
        seeds = [{int(p[1]) for p in pool if p[0] == "gen"} for pool in pools]
        assert not seeds[0] & seeds[1], "the two workers' pools share generated courses"
        base = pcfg.seed * STREAM_STRIDE
        assert all(base <= s < base + STREAM_STRIDE for s in seeds[1]), "worker 1 left its stream's seed range"
    finally:
        col.close()
