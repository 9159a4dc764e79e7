"""Agents that act in the simulator, N episodes in lockstep.

An agent follows one small protocol so the rollout loop (moca_jax.evaluation.rollout) is the
same for the model, the expert and the random baseline:

    agent.begin(episodes, observations)       # a new group of N episodes (language encoded once)
    agent.act(observations, active, forced)   # -> one Decision per row (None where not active)

`forced[i]` = (action, mask) makes row i execute that action (the subgoal evaluation's expert
prefix) while the model's state is still advanced with it (teacher forcing).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from moca_jax.alfred_spec import (ACTION_TO_ID, ACTION_VOCAB, CLASSES, FRAME_SIZE, LOW_ACTIONS,
                                  class_id, class_label_from_object_id,
                                  MAX_SUBGOALS, STOP, has_interaction)
from moca_jax.agent import evasion
from moca_jax.agent.ocl import (IAState, choose_class, empty_mask, predicted_mask, select_instance,
                                shaped_mask)
from moca_jax.data import rle


@dataclass
class Episode:
    """One evaluation episode: a trajectory and the annotation (repeat_idx) whose language is used."""

    traj: dict
    repeat_idx: int
    task: str = ""  # "<task_dir>/<trial>" as in the split file


@dataclass
class Decision:
    action: str  # the action to execute, or '<<stop>>'
    mask: np.ndarray | None = None  # (H, W) bool for interactions
    predicted: str = ""  # the model's argmax before evasion ('' for non-model agents)
    pred_class: int | None = None  # the IPM's class at an interaction (None elsewhere)
    no_instance: bool = False  # OCL found no instance of pred_class (a failed interaction)
    evaded: bool = False  # obstruction evasion changed the action
    subgoal_idx: int | None = None  # the subgoal the agent is on (model: its subgoal monitor)


class Agent(Protocol):
    def begin(self, episodes: Sequence[Episode], observations: Sequence[Any]) -> None: ...

    def act(self, observations: Sequence[Any], active: Sequence[bool],
            forced: Sequence[tuple[str, np.ndarray | None] | None]) -> list[Decision | None]: ...


# ----------------------------------------------------------------------------------------------
# expert


def _frame_hw(obs) -> tuple[int, int]:
    return tuple(np.asarray(obs.rgb).shape[:2])


def object_mask(obs, object_id: str) -> np.ndarray | None:
    """Ground-truth mask of `object_id` in this observation (None if not visible)."""
    for inst, (oid, _cls) in obs.objects.items():
        if oid == object_id:
            mask = np.asarray(obs.instances) == inst
            return mask if mask.any() else None
    return None


def expert_action(traj: dict, k: int, obs) -> tuple[str, np.ndarray | None]:
    """The k-th expert low action of `traj` with its ground-truth mask.

    The mask is the target's instance mask in the current frame (PutObject targets the
    receptacle); if the target is not in the frame, the plan's RLE mask is used, resized to
    the frame (ALFRED's eval_subgoals.py decompresses that one).
    """
    low = traj["plan"]["low_actions"][k]
    action = low["discrete_action"]["action"]
    if not has_interaction(action):
        return action, None
    api = low.get("api_action", {})
    target = api.get("receptacleObjectId") if action == "PutObject" else api.get("objectId")
    mask = object_mask(obs, target) if target else None
    if mask is None and "mask" in low["discrete_action"].get("args", {}):
        import cv2

        # RLE masks are stored at the size the trajectory was rendered at (ALFRED: 300)
        size = int(traj.get("sim", {}).get("frame_size", FRAME_SIZE))
        rle_mask = rle.decode(low["discrete_action"]["args"]["mask"], size)
        h, w = _frame_hw(obs)
        if rle_mask.shape != (h, w):
            rle_mask = cv2.resize(rle_mask.astype(np.uint8), (w, h),
                                  interpolation=cv2.INTER_NEAREST).astype(bool)
        mask = rle_mask
    return action, mask if mask is not None else empty_mask(_frame_hw(obs))


class PerEpisodeAgent:
    """An agent that decides each row on its own: `act` skips the inactive rows and asks
    `decide(i, obs, forced)` for every active one (`forced`: that row's (action, mask) or None)."""

    def act(self, observations, active, forced):
        return [self.decide(i, obs, forced[i]) if active[i] else None
                for i, obs in enumerate(observations)]

    def decide(self, i: int, obs, forced) -> Decision:
        raise NotImplementedError


class ExpertAgent(PerEpisodeAgent):
    """Replays `plan.low_actions` with ground-truth masks, then STOP (the 100 % baseline)."""

    def begin(self, episodes, observations):
        self.episodes = list(episodes)
        self.k = [0] * len(self.episodes)

    def decide(self, i, obs, forced):
        plan = self.episodes[i].traj["plan"]["low_actions"]
        if forced is not None:
            action, mask = forced
        else:
            if self.k[i] >= len(plan):
                return Decision(action=STOP, predicted=STOP)
            action, mask = expert_action(self.episodes[i].traj, self.k[i], obs)
        high = plan[self.k[i]]["high_idx"]
        self.k[i] += 1
        return Decision(action=action, mask=mask, predicted=action, subgoal_idx=high)


class OCLExpertAgent(PerEpisodeAgent):
    """The expert's low actions, but each interaction's mask is the one OCL + IA choose for the
    gold class from `mask_generator`: a perfect policy behind MOCA's localisation. Its success
    rate is the ceiling that mask generator and instance association put on a model agent."""

    def __init__(self, mask_generator: Callable, *, ia: bool = True, tie_break: str = "first",
                 mask_shape: str = "instance", tie_margin: float = 0.0):
        self.mask_generator, self.ia_on, self.tie_break = mask_generator, ia, tie_break
        self.mask_shape, self.tie_margin = mask_shape, tie_margin

    def begin(self, episodes, observations):
        self.episodes = list(episodes)
        self.k = [0] * len(self.episodes)
        self.ia = [IAState() for _ in self.episodes]

    def decide(self, i, obs, forced):
        if forced is not None:
            self.k[i] += 1
            return Decision(action=forced[0], mask=forced[1])
        plan = self.episodes[i].traj["plan"]["low_actions"]
        if self.k[i] >= len(plan):
            return Decision(action=STOP, predicted=STOP)
        low = plan[self.k[i]]
        self.k[i] += 1
        action = low["discrete_action"]["action"]
        decision = Decision(action=action, predicted=action, subgoal_idx=low["high_idx"])
        if has_interaction(action):
            api = low.get("api_action", {})
            target = api.get("receptacleObjectId") if action == "PutObject" else api.get("objectId")
            decision.pred_class = class_id(class_label_from_object_id(target))
            chosen, self.ia[i] = select_instance(self.mask_generator(obs), decision.pred_class,
                                                 self.ia[i], ia=self.ia_on, tie_break=self.tie_break,
                                                 mask_shape=self.mask_shape, tie_margin=self.tie_margin)
            decision.no_instance = chosen is None
            decision.mask = (empty_mask(_frame_hw(obs)) if chosen is None
                             else shaped_mask(chosen.mask, self.mask_shape))
        return decision


class RandomAgent(PerEpisodeAgent):
    """Uniform over the 12 low actions, a random visible object's mask at interactions; it
    never predicts STOP, so episodes end at max_fails or max_steps. Seeded per episode."""

    def __init__(self, seed: int = 0):
        self.seed = seed

    def begin(self, episodes, observations):
        self.rngs = [np.random.default_rng([self.seed, zlib.crc32(f"{e.task}:{e.repeat_idx}".encode())])
                     for e in episodes]

    def decide(self, i, obs, forced):
        if forced is not None:
            return Decision(action=forced[0], mask=forced[1])
        rng = self.rngs[i]
        action = LOW_ACTIONS[int(rng.integers(len(LOW_ACTIONS)))]
        mask = None
        if has_interaction(action):
            ids = sorted(int(x) for x in np.unique(np.asarray(obs.instances)) if x != 0)
            mask = (np.asarray(obs.instances) == ids[int(rng.integers(len(ids)))]) if ids \
                else empty_mask(_frame_hw(obs))
        return Decision(action=action, mask=mask, predicted=action)


# ----------------------------------------------------------------------------------------------
# the model


@dataclass
class PolicyOutput:
    """One batched model step, as NumPy arrays (N rows)."""

    action_logits: np.ndarray  # (N, 15)
    class_logits: np.ndarray | None = None  # (N, 119) when model.ocl
    mask_logits: np.ndarray | None = None  # (N, S, S) when not model.ocl
    features: np.ndarray | None = None  # (N, h, w, C) frozen-encoder features of the frames
    subgoal: np.ndarray | None = None  # (N,) the subgoal monitor's low_to_high_idx / 25


class Policy(Protocol):
    """The model side: language once per group, then one batched step per tick."""

    def begin(self, episodes: Sequence[Episode]) -> None: ...

    def step(self, frames: Sequence, prev_actions_N: np.ndarray,
             active_N: np.ndarray) -> PolicyOutput: ...


GO = -1  # prev_action id of the first step: the learned `go` vector (contracts §4)


class ModelAgent:
    """MOCA's inference: greedy action, OE, and OCL + IA at interactions.

    `eval_cfg` is the EvalConfig (oe, oe_epsilon, oe_feed, ia, tie_break, tie_margin, class_choice,
    mask_shape, mask_threshold); `ocl` is
    model.ocl; `mask_generator(obs) -> list[Detection]`; `oe_feed` may be overridden (the
    subgoal evaluation feeds the executed action, as eval_subgoals.py does).
    """

    def __init__(self, policy: Policy, mask_generator: Callable | None, eval_cfg, *, ocl: bool = True,
                 oe_feed: str | None = None):
        if ocl and mask_generator is None:
            raise ValueError("model.ocl=True needs a mask generator (eval.mask_generator)")
        self.policy = policy
        self.mask_generator = mask_generator
        self.cfg = eval_cfg
        self.ocl = ocl
        self.oe_feed = oe_feed or eval_cfg.oe_feed
        if self.oe_feed not in ("predicted", "executed"):
            raise ValueError(f"eval.oe_feed is {self.oe_feed!r}; expected predicted or executed")

    def with_feed(self, oe_feed: str | None) -> "ModelAgent":
        """The same model and mask generator with another feedback choice (no reload/recompile)."""
        return ModelAgent(self.policy, self.mask_generator, self.cfg, ocl=self.ocl,
                          oe_feed=oe_feed or self.cfg.oe_feed)

    def begin(self, episodes, observations):
        n = len(episodes)
        self.policy.begin(episodes)
        self.fed = np.full(n, GO, np.int32)
        self.prev_action: list[str | None] = [None] * n
        self.prev_frame: list[np.ndarray | None] = [None] * n
        self.prev_feat: list[np.ndarray | None] = [None] * n
        self.ia = [IAState() for _ in range(n)]
        self.last_obs = list(observations)

    def act(self, observations, active, forced):
        for i, obs in enumerate(observations):
            if active[i]:
                self.last_obs[i] = obs
        # whole observations: an encoder may need more than the RGB (perception.mode='semantic')
        out = self.policy.step(list(self.last_obs), self.fed.copy(), np.asarray(active, bool))
        decisions: list[Decision | None] = []
        for i, obs in enumerate(observations):
            if not active[i]:
                decisions.append(None)
                continue
            feat = None if out.features is None else out.features[i]
            if forced[i] is not None:
                action, mask = forced[i]
                decisions.append(Decision(action=action, mask=mask, predicted=action))
                self._advance(i, action, ACTION_TO_ID[action], obs, feat)
                continue
            decisions.append(self._decide(i, obs, out, feat))
        return decisions

    def _advance(self, i, executed: str, fed_id: int, obs, feat):
        self.prev_action[i] = executed
        self.prev_frame[i] = np.asarray(obs.rgb)
        self.prev_feat[i] = feat
        self.fed[i] = fed_id

    def _decide(self, i, obs, out: PolicyOutput, feat) -> Decision:
        logits = np.asarray(out.action_logits[i])
        pred_id = int(np.argmax(logits))
        predicted = ACTION_VOCAB[pred_id]
        action = evasion.evade(self.cfg.oe, predicted, logits, prev_action=self.prev_action[i],
                               frame=np.asarray(obs.rgb), prev_frame=self.prev_frame[i], feat=feat,
                               prev_feat=self.prev_feat[i], epsilon=self.cfg.oe_epsilon)
        decision = Decision(action=action, predicted=predicted, evaded=action != predicted)
        if out.subgoal is not None:
            decision.subgoal_idx = int(round(float(out.subgoal[i]) * MAX_SUBGOALS))
        fed_id = pred_id if self.oe_feed == "predicted" else ACTION_TO_ID[action]
        self._advance(i, action, fed_id, obs, feat)
        if action == STOP or not has_interaction(action):
            return decision
        hw = _frame_hw(obs)
        if self.ocl:
            detections = self.mask_generator(obs)
            pred_class = choose_class(out.class_logits[i], detections, self.cfg.class_choice)
            chosen, self.ia[i] = select_instance(detections, pred_class, self.ia[i], ia=self.cfg.ia,
                                                 tie_break=self.cfg.tie_break,
                                                 mask_shape=self.cfg.mask_shape, tie_margin=self.cfg.tie_margin)
            decision.pred_class = pred_class
            if chosen is None:
                decision.no_instance = True
                decision.mask = empty_mask(hw)
            else:
                decision.mask = shaped_mask(chosen.mask, self.cfg.mask_shape)
        else:
            decision.mask = predicted_mask(out.mask_logits[i], hw, self.cfg.mask_threshold)
        return decision


def class_name(class_id: int | None) -> str:
    return "" if class_id is None else CLASSES[class_id]
