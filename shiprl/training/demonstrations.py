"""Demonstrations: episodes of a search controller put in the replay buffer before training.

The learners reach the pursuit baseline's success and lose the same starts it loses, among
them starts near a wall, heading out, that a hard turn to one side saves (docs/results.md, "How
close to the attainable"). ``demonstrations.episodes`` rolls the controller that
:mod:`shiprl.analysis.reachability` searches for, start by start, from that many starts of
their own: the shortest hard turn of the family that passes the gate, then the pursuit (the
pursuit alone where it passes), and stores the passing episodes' transitions in the replay
buffer as the collector would (only the loss's keys), before the first collected batch. The
learner's off-policy loss then learns from them as from its own data (Hester et al. 2018 and
Vecerik et al. 2017 fill the buffer the same way; no imitation term is added). The starts
are drawn with ``demonstrations.seed``, near a wall (``starts: edge``, the starts where the
turn matters; ``env.edge_starts.width`` deep) or uniform (``starts: random``).

The search simulates the controller: it is a planner with the model, not a policy, which is
why it demonstrates and does not replace the learner.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import step_mdp

from shiprl.envs.dynamics import ShipParams
from shiprl.envs.rewards import RewardParams
from shiprl.envs.ship_env import ShipSteeringEnv, sample_edge_starts
from shiprl.envs.task import sample_currents
from shiprl.evaluation.baselines import PursuitController
from shiprl.training.n_step import STEPS_KEY

DEMONSTRATION_STARTS = ("edge", "random")


def check_demonstrations(cfg, params: ShipParams) -> None:
    """Refuse values of ``demonstrations`` the controller cannot demonstrate, naming the key."""
    demo = cfg.get("demonstrations")
    if demo is None:
        return
    episodes = demo.episodes
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 0:
        raise ValueError(f"demonstrations.episodes={episodes!r} is invalid: expected an "
                         "integer >= 0 (0: no demonstrations)")
    if demo.starts not in DEMONSTRATION_STARTS:
        raise ValueError(f"demonstrations.starts={demo.starts!r} is invalid: expected one of "
                         f"{DEMONSTRATION_STARTS}")
    if episodes == 0:
        return
    for split in ("validation", "test"):
        if demo.seed == cfg.eval[f"{split}_seed"]:
            raise ValueError(f"demonstrations.seed={demo.seed!r} is invalid: it is "
                             f"eval.{split}_seed, whose starts must not be trained on "
                             "(expected another seed)")
    if params.has_course:
        raise ValueError(f"demonstrations.episodes={episodes!r} is invalid with "
                         f"env.course.name={params.course.name!r}: the search controller "
                         "steers through one gate (expected 0, or the paper's gate)")
    prior = str(cfg.algo.get("prior", "none"))
    if prior != "none":
        raise ValueError(f"demonstrations.episodes={episodes!r} is invalid with "
                         f"algo.prior={prior!r}: the demonstrations' actions are rates, not "
                         "residuals (expected 0, or algo.prior=none)")


def demonstration_starts(num: int, kind: str, params: ShipParams, edge_width: float,
                         seed: int) -> torch.Tensor:
    """``num`` start states ``[num, 4]`` (``[num, 6]`` with their currents under a current),
    near a wall heading out (``edge``) or uniform (``random``), from a generator of ``seed``."""
    if kind == "random":  # the evaluation's own random starts, of this seed
        from shiprl.evaluation.evaluate import make_starts  # evaluation imports validation

        return make_starts("random", num, seed, params)
    generator = torch.Generator().manual_seed(int(seed))
    starts = sample_edge_starts(num, params, edge_width, generator)
    if params.has_current:
        starts = torch.cat([starts, sample_currents(num, params, generator)], -1)
    return starts


class TurnThenPursue(torch.nn.Module):
    """Per ship: ``direction * max_rate`` for its first ``turn_steps`` steps, then the
    pursuit baseline (over ground under a current). Reads the observation and the step
    count of the environment's tensordict, as a TorchRL policy does."""

    def __init__(self, direction: torch.Tensor, turn_steps: torch.Tensor, params: ShipParams):
        super().__init__()
        self.hard = (direction.float() * params.max_rate).unsqueeze(-1)
        self.turn_steps = turn_steps.unsqueeze(-1)
        self.pursuit = PursuitController(params, over_ground=params.has_current)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        steer = self.pursuit(tensordict.get("observation"))
        turning = tensordict.get("step_count") < self.turn_steps
        tensordict.set("action", torch.where(turning, self.hard, steer).to(steer.dtype))
        return tensordict


@torch.no_grad()
def demonstrations(starts: torch.Tensor, params: ShipParams, reward: RewardParams
                   ) -> TensorDictBase:
    """The transitions ``[T]`` (flat) of the search controller's passing episodes from
    ``starts``, in the training environment's keys (``observation``, ``action``, ``next``:
    ``observation``, ``reward``, ``done``, ``terminated``, ...), each episode to its end."""
    from shiprl.analysis.reachability import reachability  # analysis imports training

    reach = reachability(starts, params)
    keep = torch.as_tensor(reach.reachable)
    starts = starts[keep]
    if len(starts) == 0:
        return TensorDict(batch_size=[0])
    controller = TurnThenPursue(torch.as_tensor(reach.turn)[keep],
                                torch.as_tensor(reach.turn_steps)[keep], params)
    env = ShipSteeringEnv(len(starts), init="random", params=params, reward=reward,
                          check_actions=False)
    td = env.reset_to(starts)
    sailing = torch.ones(len(starts), dtype=torch.bool)
    steps = []
    for _ in range(params.episode_steps):
        td = env.step(controller(td))
        steps.append(td[sailing].clone())
        sailing = sailing & ~td.get(("next", "done")).squeeze(-1)
        if not bool(sailing.any()):
            break
        td = step_mdp(td)
    return torch.cat(steps) if steps else TensorDict(batch_size=[0])


def add_demonstrations(cfg, params: ShipParams, reward: RewardParams, replay_buffer,
                       keys, device: torch.device | str = "cpu") -> int:
    """Fill ``replay_buffer`` with the configured demonstrations (only ``keys``); the number
    of transitions added (0 when ``demonstrations.episodes`` is 0 or absent)."""
    demo = cfg.get("demonstrations")
    if demo is None or demo.episodes == 0:
        return 0
    starts = demonstration_starts(demo.episodes, demo.starts, params,
                                  cfg.env.edge_starts.width, demo.seed)
    transitions = demonstrations(starts, params, reward)
    if transitions.numel():
        stored = transitions.select(*keys, strict=False)
        if STEPS_KEY in keys:  # n-step returns: a demonstrated transition is one step
            stored.set(STEPS_KEY, torch.ones(*stored.batch_size, 1, dtype=torch.int64))
        replay_buffer.extend(stored.to(device))
    return transitions.numel()
