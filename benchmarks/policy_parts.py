"""Where a PPO minibatch of the zoo's graph policy spends its time, against MlpPolicy's whole minibatch.

Prints the CPU time (``time.process_time``, the median of ``--reps``; one thread) of forward +
backward on one minibatch of coop_nav rows (whole worlds, as MAPPO samples them) for:

- ``minibatch``: ``evaluate_actions``, a PPO-like loss and ``backward``, for the zoo's graph
  policy (attention actor, 2-layer GAT critic over the full graph) and for MlpPolicy;
- ``actor``, ``critic``: each extractor alone on the split rows (forward + backward of the sum of
  squares of its features), and each forward alone;
- ``heads``: the MLP heads, the Gaussian and the value head on fixed features.

To compare two commits, run it on each (``PYTHONPATH=OTHER_CHECKOUT python benchmarks/policy_parts.py``)
in turn, a few times: CPU time is steadier than wall time on a shared machine, not immune.

    python benchmarks/policy_parts.py [--batch 2048] [--reps 40]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch as th

from gbsrl_sb3.algos.ppo import MAPPO
from gbsrl_sb3.nn.extractors import trim_padding
from gbsrl_sb3.nn.policies import GraphActorCriticPolicy

th.set_num_threads(1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch", type=int, default=2048, help="minibatch rows (whole 4-robot worlds)")
    parser.add_argument("--reps", type=int, default=40, help="timed repetitions of each part")
    args = parser.parse_args()

    from policy_cost import make_env, median_ms, minibatch_step  # the benchmark's env, timer and PPO step (this directory)

    def cpu_ms(fn: Callable[[], object], reps: int) -> float:  # CPU time, after 5 warm-up calls
        return median_ms(fn, reps, warmup=5, clock=time.process_time)

    venv, layout = make_env("coop_nav", 32)
    kw = dict(n_steps=256, batch_size=args.batch, n_epochs=5, seed=0, device="cpu")
    graph = MAPPO(GraphActorCriticPolicy, venv, policy_kwargs=dict(layout=layout, gat_layers=2, critic_graph="full"), **kw)
    mlp = MAPPO("MlpPolicy", venv, **kw)
    rows = venv.reset()
    obs = th.as_tensor(np.concatenate([rows] * (args.batch // len(rows) + 1))[: args.batch])
    actions = th.as_tensor(np.random.default_rng(0).uniform(-1, 1, (args.batch, 2)), dtype=th.float32)

    pol = graph.policy
    actor, critic = pol.pi_features_extractor, pol.vf_features_extractor
    parts = trim_padding(layout.split(obs))
    f_pi, f_vf = actor.forward_parts(parts).detach(), critic.forward_parts(parts).detach()

    def heads() -> None:
        dist = pol._get_action_dist_from_latent(pol.mlp_extractor.forward_actor(f_pi))
        value = pol.value_net(pol.mlp_extractor.forward_critic(f_vf))
        (dist.log_prob(actions).mean() + value.pow(2).mean() + dist.entropy().mean()).backward()

    timings = [
        ("minibatch, graph policy (zoo)", lambda: minibatch_step(pol, obs, actions)),
        ("minibatch, MlpPolicy", lambda: minibatch_step(mlp.policy, obs, actions)),
        ("actor fwd+bwd", lambda: actor.forward_parts(parts).pow(2).mean().backward()),
        ("critic fwd+bwd", lambda: critic.forward_parts(parts).pow(2).mean().backward()),
        ("heads fwd+bwd", heads),
    ]
    print(f"coop_nav {layout}, {args.batch} rows, torch threads={th.get_num_threads()}, CPU ms (median of {args.reps})")
    for name, fn in timings:
        print(f"{name:<32}{cpu_ms(fn, args.reps):>8.2f}")
    with th.no_grad():
        for name, module in (("actor fwd", actor), ("critic fwd", critic)):
            print(f"{name:<32}{cpu_ms(lambda m=module: m.forward_parts(parts), args.reps):>8.2f}")


if __name__ == "__main__":
    main()
