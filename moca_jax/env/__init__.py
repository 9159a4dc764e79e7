"""moca_jax.env: the household simulator (ALFRED's tasks, actions and goal conditions).

Layers, each usable alone:
  objects  the class catalogue (affordances, sizes, shapes, rooms)
  scene    Scene = plain data (room, navigable grid, objects, appearance); generate_scene,
           scene_to_alfred / scene_from_alfred, SEEN_SCENES / UNSEEN_SCENES
  world    World state and the 12 actions with THOR-like preconditions and ALFRED's hooks
  render   Renderer: egocentric RGB + instance ids
  tasks    Task, goal_conditions_met (ALFRED's counts), subgoal_satisfied
  env      Env (docs/contracts.md §2), iter_trajectory_frames
  grounded ALFRED's own trajectories on their rebuilt floor plans (alfred-scenes, alfred-replay)
  grounded_data  ALFRED's splits as a dataset root on them (data.source=alfred_grounded)

This package imports nothing of the project but `moca_jax.alfred_spec`.
"""

from moca_jax.env.objects import CATALOGUE, ObjectClass
from moca_jax.env.scene import (
    GRID, SEEN_SCENES, UNSEEN_SCENES, AgentPose, Scene, SceneError, SceneObject, generate_scene,
    is_unseen, room_kind, scene_from_alfred, scene_to_alfred,
)
from moca_jax.env.world import ActionResult, World
from moca_jax.env.render import Renderer
from moca_jax.env.tasks import Task, TaskError, goal_conditions_met, goal_satisfied, subgoal_satisfied
from moca_jax.env.env import Env, EnvError, Observation, ReplayError, StepInfo, iter_trajectory_frames

__all__ = [
    "CATALOGUE", "ObjectClass", "GRID", "SEEN_SCENES", "UNSEEN_SCENES", "AgentPose", "Scene",
    "SceneError", "SceneObject", "generate_scene", "is_unseen", "room_kind", "scene_from_alfred",
    "scene_to_alfred", "ActionResult", "World", "Renderer", "Task", "TaskError",
    "goal_conditions_met", "goal_satisfied", "subgoal_satisfied", "Env", "EnvError",
    "Observation", "ReplayError", "StepInfo", "iter_trajectory_frames",
]

# tasks, expert, language and the dataset tools (sampler, expert, language, trajectory, generate)
from moca_jax.env.sampler import sample_task
from moca_jax.env.expert import ExpertFailure, expert_trajectory
from moca_jax.env.language import annotate
from moca_jax.env.trajectory import check_traj
from moca_jax.env.generate import generate_dataset, replay_dataset

__all__ += ["sample_task", "ExpertFailure", "expert_trajectory", "annotate", "check_traj",
            "generate_dataset", "replay_dataset"]
