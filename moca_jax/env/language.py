"""Templated language for expert trajectories: ALFRED's `turk_annotations.anns`.

Each annotation is one simulated annotator: a goal sentence (`task_desc`) and one step
instruction per subgoal (`high_descs`, aligned 1:1 with `high_idx`, the final NoOp excluded).
Annotators differ in their templates, their names for objects (counter / countertop, fridge /
refrigerator, ...) and in how precisely they describe a walk, like ALFRED's Turkers.

Navigation steps are generated from the expert's actual low-level path (its turns and straight
runs), so the step instructions carry what the action policy needs, while the goal sentence
alone does not determine the actions (MOCA's APM/IPM split relies on this).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from moca_jax.alfred_spec import class_label_from_object_id, has_interaction, interaction_object_id
from moca_jax.env.tasks import Task

# ----------------------------------------------------------------------------------------------
# object names people use

# Several names per class, the first the most common. Classes not listed fall back to their
# CamelCase split ("AlarmClock" -> "alarm clock").
NAMES: dict[str, tuple[str, ...]] = {
    "CounterTop": ("counter", "countertop"),
    "Fridge": ("fridge", "refrigerator"),
    "SinkBasin": ("sink", "sink basin", "basin"),
    "Sink": ("sink",),
    "Microwave": ("microwave", "microwave oven"),
    "DiningTable": ("table", "dining table", "kitchen table"),
    "CoffeeTable": ("coffee table", "table", "low table"),
    "SideTable": ("side table", "end table", "night stand"),
    "Desk": ("desk", "work desk"),
    "Dresser": ("dresser", "chest of drawers"),
    "Cabinet": ("cabinet", "cupboard"),
    "Drawer": ("drawer",),
    "Shelf": ("shelf", "shelves"),
    "StoveBurner": ("stove", "burner", "stove burner"),
    "GarbageCan": ("trash can", "garbage can", "bin", "trash bin"),
    "Sofa": ("couch", "sofa"),
    "ArmChair": ("armchair", "chair"),
    "Bed": ("bed",),
    "Ottoman": ("ottoman", "footrest"),
    "Cart": ("cart", "trolley"),
    "TVStand": ("tv stand", "television stand"),
    "Toilet": ("toilet",),
    "BathtubBasin": ("bathtub", "tub"),
    "Bathtub": ("bathtub", "tub"),
    "ToiletPaperHanger": ("toilet paper holder", "toilet paper hanger"),
    "TowelHolder": ("towel rack", "towel holder"),
    "HandTowelHolder": ("hand towel holder", "towel ring"),
    "LaundryHamper": ("laundry hamper", "hamper", "laundry basket"),
    "Safe": ("safe",),
    "CoffeeMachine": ("coffee maker", "coffee machine"),
    "Toaster": ("toaster",),
    "DeskLamp": ("desk lamp", "lamp"),
    "FloorLamp": ("floor lamp", "lamp", "standing lamp"),
    "Faucet": ("faucet", "tap", "water"),
    "Knife": ("knife", "kitchen knife"),
    "ButterKnife": ("butter knife", "knife"),
    "Mug": ("mug", "coffee mug", "cup"),
    "Cup": ("cup", "glass"),
    "Bowl": ("bowl",),
    "Plate": ("plate", "dish"),
    "Pan": ("pan", "frying pan", "skillet"),
    "Pot": ("pot", "cooking pot"),
    "Kettle": ("kettle", "tea kettle"),
    "Lettuce": ("lettuce", "head of lettuce"),
    "Tomato": ("tomato",),
    "Potato": ("potato",),
    "Apple": ("apple",),
    "Bread": ("bread", "loaf of bread"),
    "Egg": ("egg",),
    "DishSponge": ("sponge", "dish sponge"),
    "SoapBar": ("soap", "bar of soap", "soap bar"),
    "SoapBottle": ("soap bottle", "bottle of soap", "soap dispenser"),
    "SprayBottle": ("spray bottle", "spray"),
    "ToiletPaper": ("toilet paper", "roll of toilet paper"),
    "ToiletPaperRoll": ("toilet paper roll", "roll of toilet paper"),
    "PaperTowelRoll": ("paper towels", "paper towel roll"),
    "HandTowel": ("hand towel", "towel"),
    "Towel": ("towel", "bath towel"),
    "Cloth": ("cloth", "rag", "washcloth"),
    "RemoteControl": ("remote", "remote control", "tv remote"),
    "CellPhone": ("phone", "cell phone", "cellphone"),
    "CreditCard": ("credit card", "card"),
    "KeyChain": ("keys", "key chain", "set of keys"),
    "Laptop": ("laptop", "computer"),
    "Book": ("book",),
    "Newspaper": ("newspaper", "paper"),
    "Pillow": ("pillow", "cushion"),
    "AlarmClock": ("alarm clock", "clock"),
    "Watch": ("watch", "wrist watch"),
    "Pencil": ("pencil",),
    "Pen": ("pen",),
    "CD": ("cd", "disc", "compact disc"),
    "Statue": ("statue", "figurine"),
    "Vase": ("vase",),
    "Candle": ("candle",),
    "TissueBox": ("tissue box", "box of tissues", "tissues"),
    "Box": ("box", "cardboard box"),
    "WineBottle": ("wine bottle", "bottle of wine"),
    "Glassbottle": ("glass bottle", "bottle"),
    "BaseballBat": ("baseball bat", "bat"),
    "BasketBall": ("basketball", "ball"),
    "TennisRacket": ("tennis racket", "racket"),
    "TeddyBear": ("teddy bear", "stuffed bear"),
    "PepperShaker": ("pepper shaker", "pepper"),
    "SaltShaker": ("salt shaker", "salt"),
    "Spatula": ("spatula",),
    "Ladle": ("ladle",),
    "Spoon": ("spoon",),
    "Fork": ("fork",),
    "WateringCan": ("watering can",),
    "Plunger": ("plunger",),
    "ScrubBrush": ("scrub brush", "brush"),
    "Television": ("television", "tv"),
    "HousePlant": ("plant", "house plant"),
    "Footstool": ("footstool", "stool"),
    "Chair": ("chair",),
}

# Containers one puts things *in*; everything else is a surface one puts things *on*.
_IN_CLASSES = frozenset({
    "Fridge", "Microwave", "Cabinet", "Drawer", "SinkBasin", "Sink", "GarbageCan", "Bowl",
    "Mug", "Cup", "Pot", "Box", "Safe", "LaundryHamper", "BathtubBasin", "Bathtub",
    "Dresser", "Kettle",
})

NUMBER_WORDS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine",
                "ten", "eleven", "twelve")


def camel_words(cls: str) -> str:
    """'AlarmClock' -> 'alarm clock', 'TVStand' -> 'tv stand'."""
    return re.sub(r"(?<=[a-z])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", " ", cls).lower()


def base_class(cls: str) -> str:
    """'AppleSliced' -> 'Apple'."""
    return cls[: -len("Sliced")] if cls.endswith("Sliced") else cls


def names_for(cls: str) -> tuple[str, ...]:
    """Every name an annotator may use for a class (a slice is 'apple slice', 'slice of apple')."""
    if cls.endswith("Sliced"):
        whole = names_for(base_class(cls))[0]
        return (f"{whole} slice", f"slice of {whole}", f"piece of {whole}")
    return NAMES.get(cls, (camel_words(cls),))


def preposition(recep_cls: str) -> str:
    return "in" if recep_cls in _IN_CLASSES else "on"


def plural(name: str) -> str:
    if name.startswith("slice of "):
        return "slices of " + name[len("slice of "):]
    if name.startswith("piece of "):
        return "pieces of " + name[len("piece of "):]
    head, _, tail = name.partition(" of ")
    if tail:  # 'bar of soap' -> 'bars of soap'
        return plural(head) + " of " + tail
    if name.endswith(("s", "sh", "ch", "x")):
        return name + "es"
    if name.endswith("y") and not name.endswith(("ay", "ey", "oy")):
        return name[:-1] + "ies"
    if name.endswith("o") and name not in ("cd",):
        return name + "es"
    return name + "s"


def article(name: str) -> str:
    return ("an " if name[0] in "aeiou" else "a ") + name


# ----------------------------------------------------------------------------------------------
# the input: what the expert did, in terms a describer needs


@dataclass
class StepInfo:
    """One subgoal of the expert's plan, as the language generator sees it.

    action: one of alfred_spec.HIGH_ACTIONS (not NoOp). target: class name of the main target
    (the destination of a GotoLocation, the object of a Pickup/Put/Heat/..., the lamp of a
    Toggle). recep: the receptacle (destination of a Put, the source of a Pickup).
    nav: the low-level actions of a GotoLocation. opened: class of a container that was opened
    (and closed) as part of this subgoal, '' if none. landmark: see below.
    """

    action: str
    target: str
    recep: str = ""
    nav: tuple[str, ...] = ()
    opened: str = ""
    # A nearby object that tells this instance from others, as seen by the agent:
    # (relation, class), relation one of 'left of', 'right of', 'behind', 'in front of'.
    landmark: tuple[str, str] | None = None


@dataclass
class _Annotator:
    """One simulated annotator's habits."""

    rng: np.random.Generator
    precise: bool  # counts steps ("walk forward three steps") instead of "walk forward a bit"
    chosen_names: dict[str, str] = field(default_factory=dict)

    def pick(self, options):
        return options[int(self.rng.integers(len(options)))]

    def name(self, cls: str) -> str:
        # An annotator sticks to one name per class within an annotation, as people do.
        if cls not in self.chosen_names:
            self.chosen_names[cls] = self.pick(names_for(cls))
        return self.chosen_names[cls]


# ----------------------------------------------------------------------------------------------
# navigation: the actual path in words


def path_segments(nav: tuple[str, ...] | list[str]) -> list[tuple[str, int]]:
    """Compress low-level navigation into [('left'|'right'|'around', 0) | ('forward', n) |
    ('up'|'down', k)] segments, in order. Two quarter turns the same way are 'around'."""
    segs: list[tuple[str, int]] = []
    for a in nav:
        if a == "MoveAhead_25":
            if segs and segs[-1][0] == "forward":
                segs[-1] = ("forward", segs[-1][1] + 1)
            else:
                segs.append(("forward", 1))
        elif a in ("RotateLeft_90", "RotateRight_90"):
            side = "left" if a == "RotateLeft_90" else "right"
            if segs and segs[-1] == (side, 0):
                segs[-1] = ("around", 0)
            elif segs and segs[-1][0] == "around":
                # three quarter turns one way equal one the other way; the expert never does it,
                # but describe the net turn.
                segs[-1] = ("right" if side == "left" else "left", 0)
            else:
                segs.append((side, 0))
        elif a in ("LookUp_15", "LookDown_15"):
            d = "up" if a == "LookUp_15" else "down"
            if segs and segs[-1][0] == d:
                segs[-1] = (d, segs[-1][1] + 1)
            else:
                segs.append((d, 1))
    return segs


def _turn_phrase(ann: _Annotator, side: str) -> str:
    if side == "around":
        return ann.pick(("turn around", "turn around", "make a u-turn", "turn to face the other way"))
    return ann.pick((f"turn {side}", f"turn {side}", f"turn to the {side}", f"go {side}", f"hang a {side}",
                     f"make a {side}", f"turn to your {side}"))


def _forward_phrase(ann: _Annotator, n: int) -> str:
    if ann.precise and n < len(NUMBER_WORDS):
        steps = "step" if n == 1 else "steps"
        return ann.pick((f"walk forward {NUMBER_WORDS[n]} {steps}",
                         f"take {NUMBER_WORDS[n]} {steps} forward",
                         f"go {NUMBER_WORDS[n]} {steps} ahead"))
    if n == 1:
        return ann.pick(("take a step forward", "step forward", "move ahead a step"))
    if n <= 4:
        return ann.pick(("walk forward a bit", "go forward a few steps", "move a little forward",
                         "take a few steps forward"))
    if n <= 9:
        return ann.pick(("walk forward", "go straight", "walk straight ahead", "head forward",
                         "move forward", "continue forward", "proceed ahead"))
    return ann.pick(("walk across the room", "go all the way forward", "walk straight a long way",
                     "keep walking forward", "cross the room", "walk to the far side of the room"))


def describe_path(ann: _Annotator, nav, dest_cls: str) -> str:
    """'Turn left, walk forward a bit, then turn right and go to the sink.'"""
    segs = path_segments(nav)
    dest = ann.name(dest_cls)
    body = [s for s in segs if s[0] not in ("up", "down")]
    look = [s[0] for s in segs if s[0] in ("up", "down")]
    last_look = look[-1] if look else ""
    parts = []
    for kind, n in body:
        parts.append(_forward_phrase(ann, n) if kind == "forward" else _turn_phrase(ann, kind))
    if not parts:
        if last_look:
            return ann.pick((f"look {last_look} at the {dest}", f"look {last_look} toward the {dest}",
                             f"face the {dest} and look {last_look}"))
        return ann.pick((f"face the {dest}", f"stay at the {dest}"))
    ends_with_turn = body[-1][0] != "forward"
    if ends_with_turn:
        tail = ann.pick((f"to face the {dest}", f"to the {dest}", f"so you face the {dest}"))
        parts[-1] = f"{parts[-1]} {tail}"
    else:
        tail = ann.pick((f"to the {dest}", f"up to the {dest}", f"until you reach the {dest}"))
        parts[-1] = f"{parts[-1]} {tail}"
    if len(parts) == 1:
        text = parts[0]
    else:
        joiner = ann.pick((", then ", " and then ", ", and "))
        text = ", ".join(parts[:-1]) + joiner + parts[-1]
    if last_look and ann.rng.random() < 0.5:
        text += f" and look {last_look}"
    return text


# ----------------------------------------------------------------------------------------------
# step instructions


def _step_text(ann: _Annotator, step: StepInfo, task: Task) -> str:
    a = step.action
    obj = ann.name(step.target) if step.target else ""
    if a == "GotoLocation":
        return describe_path(ann, step.nav, step.target)
    if a == "PickupObject":
        src = ann.name(step.recep) if step.recep else ""
        if step.opened:
            c = ann.name(step.opened)
            return ann.pick((f"open the {c}, take out the {obj} and close the {c}",
                             f"open the {c}, grab the {obj}, then shut the {c}",
                             f"take the {obj} out of the {c} and close it"))
        if step.landmark and ann.rng.random() < 0.7:
            rel, lm = step.landmark
            rel = {"left of": "to the left of", "right of": "to the right of"}.get(rel, rel)
            where = f" on the {src}" if src and preposition(step.recep) == "on" and ann.rng.random() < 0.5 else ""
            return ann.pick((f"pick up the {obj} {rel} the {ann.name(lm)}{where}",
                             f"take the {obj} that is {rel} the {ann.name(lm)}{where}",
                             f"grab the {obj} {rel} the {ann.name(lm)}"))
        if src:
            return ann.pick((f"pick up the {obj} from the {src}", f"take the {obj} off the {src}",
                             f"grab the {obj} {preposition(step.recep)} the {src}",
                             f"pick up the {obj}", f"lift the {obj} from the {src}",
                             f"take the {obj} from the {src}"))
        return ann.pick((f"pick up the {obj}", f"grab the {obj}", f"take the {obj}"))
    if a == "PutObject":
        dst = ann.name(step.recep)
        p = preposition(step.recep)
        if step.opened:
            c = ann.name(step.opened)
            return ann.pick((f"open the {c}, put the {obj} inside and close it",
                             f"place the {obj} in the {c} and close it",
                             f"open the {c}, put the {obj} in and close the {c}"))
        text = ann.pick((f"put the {obj} {p} the {dst}", f"place the {obj} {p} the {dst}",
                         f"set the {obj} down {p} the {dst}", f"leave the {obj} {p} the {dst}",
                         f"drop the {obj} {p} the {dst}", f"position the {obj} {p} the {dst}"))
        if step.landmark and ann.rng.random() < 0.5:
            rel, lm = step.landmark
            rel = {"left of": "to the left of", "right of": "to the right of"}.get(rel, rel)
            text += f", {rel} the {ann.name(lm)}"
        return text
    if a == "HeatObject":
        m = ann.name("Microwave")
        return ann.pick((f"heat the {obj} in the {m}, then take it out",
                         f"put the {obj} in the {m}, turn it on, then take the {obj} back out",
                         f"warm the {obj} up in the {m} and remove it",
                         f"cook the {obj} in the {m}", f"heat up the {obj} using the {m}"))
    if a == "CoolObject":
        f = ann.name("Fridge")
        return ann.pick((f"chill the {obj} in the {f}, then take it out",
                         f"put the {obj} in the {f} to cool it and take it back out",
                         f"cool the {obj} in the {f}", f"refrigerate the {obj} for a moment",
                         f"open the {f}, put the {obj} in, close it, then take the {obj} out again"))
    if a == "CleanObject":
        s = ann.name("SinkBasin")
        return ann.pick((f"rinse the {obj} in the {s}, then take it out",
                         f"put the {obj} in the {s}, turn the water on and off, and pick it up",
                         f"wash the {obj} in the {s}", f"clean the {obj} under the faucet",
                         f"wash off the {obj} in the {s} and pick it back up"))
    if a == "SliceObject":
        return ann.pick((f"slice the {obj}", f"cut the {obj} with the knife",
                         f"use the knife to slice the {obj}", f"cut the {obj} into slices",
                         f"slice up the {obj}", f"chop the {obj}"))
    if a == "ToggleObject":
        return ann.pick((f"turn on the {obj}", f"switch on the {obj}", f"turn the {obj} on",
                         f"switch the {obj} on", f"click on the {obj}", f"light the {obj}"))
    raise ValueError(f"no step template for high-level action {a!r}")


# ----------------------------------------------------------------------------------------------
# goal sentences


def _goal_text(ann: _Annotator, task: Task) -> str:
    cls = task.object_target + ("Sliced" if task.object_sliced else "")
    obj = ann.name(cls)
    par = ann.name(task.parent_target) if task.parent_target else ""
    p = preposition(task.parent_target) if task.parent_target else "on"
    t = task.task_type
    if t == "pick_and_place_simple":
        opts = [f"put {article(obj)} {p} the {par}", f"place {article(obj)} {p} the {par}",
                f"move {article(obj)} to the {par}", f"take {article(obj)} to the {par}",
                f"bring {article(obj)} over to the {par}"]
        if task.object_sliced:
            opts.append(f"put a sliced {names_for(task.object_target)[0]} {p} the {par}")
        return ann.pick(opts)
    if t == "pick_two_obj_and_place":
        objs = plural(obj)
        return ann.pick((f"put two {objs} {p} the {par}", f"place two {objs} {p} the {par}",
                         f"move a pair of {objs} to the {par}", f"put both {objs} {p} the {par}",
                         f"carry two {objs} to the {par}"))
    if t == "look_at_obj_in_light":
        lamp = ann.name(task.toggle_target)
        return ann.pick((f"look at {article(obj)} under the {lamp}",
                         f"examine the {obj} by the light of the {lamp}",
                         f"hold the {obj} and turn on the {lamp}",
                         f"inspect {article(obj)} in the light of a {lamp}",
                         f"look at the {obj} with the {lamp} on"))
    if t == "pick_clean_then_place_in_recep":
        return ann.pick((f"put a clean {obj} {p} the {par}", f"rinse {article(obj)} and put it {p} the {par}",
                         f"wash the {obj} and place it {p} the {par}",
                         f"place a washed {obj} {p} the {par}", f"put a rinsed {obj} {p} the {par}"))
    if t == "pick_heat_then_place_in_recep":
        return ann.pick((f"put a heated {obj} {p} the {par}", f"heat {article(obj)} and put it {p} the {par}",
                         f"place a warm {obj} {p} the {par}",
                         f"microwave the {obj} and set it {p} the {par}",
                         f"put a hot {obj} {p} the {par}"))
    if t == "pick_cool_then_place_in_recep":
        return ann.pick((f"put a chilled {obj} {p} the {par}", f"cool {article(obj)} and put it {p} the {par}",
                         f"place a cold {obj} {p} the {par}",
                         f"chill the {obj} in the fridge and put it {p} the {par}",
                         f"put a refrigerated {obj} {p} the {par}"))
    if t == "pick_and_place_with_movable_recep":
        m = ann.name(task.mrecep_target)
        mp = preposition(task.mrecep_target)
        return ann.pick((f"put {article(obj)} {mp} {article(m)} {p} the {par}",
                         f"place the {m} with the {obj} {mp} it {p} the {par}",
                         f"move {article(obj)} {mp} {article(m)} to the {par}",
                         f"put the {obj} {mp} the {m} and the {m} {p} the {par}"))
    raise ValueError(f"unknown task type {t!r}")


def _sentence(text: str) -> str:
    text = text.strip()
    return text[0].upper() + text[1:] + ("" if text.endswith(".") else ".")


def annotate(task: Task, steps: list[StepInfo], *, n: int = 3, seed: int = 0) -> list[dict]:
    """`n` annotations (ALFRED's `turk_annotations.anns` entries) for one expert trajectory.

    `steps` are the subgoals in high_idx order, the final NoOp excluded, so
    `len(ann['high_descs']) == len(steps)`. Deterministic in `seed`.
    """
    if n < 1:
        raise ValueError(f"annotations per trajectory must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    anns = []
    for k in range(n):
        # Annotator 0 counts steps, the others describe distances loosely; all mention turns.
        ann = _Annotator(np.random.default_rng(rng.integers(2**63)), precise=(k % 3 == 0))
        high_descs = [_sentence(_step_text(ann, s, task)) for s in steps]
        anns.append({
            "assignment_id": f"SIM{k}_{int(rng.integers(10**12)):012d}",
            "high_descs": high_descs,
            "task_desc": _sentence(_goal_text(ann, task)),
            "votes": [1, 1, 1],
        })
    return anns


# ----------------------------------------------------------------------------------------------
# how much the language says: is an interaction's target named by the goal, by its step?


def names_class(text: str, cls: str) -> bool:
    """Whether `text` names `cls` by one of the names annotators use for it, or their plural
    (whole words, any case): 'Chill the apple in the fridge' names Fridge and Apple."""
    low = text.lower()
    return any(re.search(rf"\b{re.escape(n)}\b", low) for name in names_for(cls) for n in (name, plural(name)))


def interaction_naming(traj: dict) -> list[tuple[str, str, bool, bool]]:
    """One (action, target class, the goal names it, the step's instruction names it) per
    interaction of the expert plan and annotation of `traj` (ALFRED's traj_data.json).

    The target is the class MOCA labels the interaction with (the receptacle for PutObject).
    A step beyond an annotation's high_descs (ALFRED's merged sentences) counts as unnamed.
    """
    out = []
    anns = traj["turk_annotations"]["anns"]
    for a in traj["plan"]["low_actions"]:
        if not has_interaction(a["discrete_action"]["action"]):
            continue
        action = a["api_action"]["action"]
        cls = class_label_from_object_id(interaction_object_id(a))
        for ann in anns:
            descs = ann["high_descs"]
            step = descs[a["high_idx"]] if a["high_idx"] < len(descs) else ""
            out.append((action, cls, names_class(ann["task_desc"], cls), names_class(step, cls)))
    return out


def naming_table(trajs) -> list[dict]:
    """Per interaction action and in total: the (interaction, annotation) pairs, and the percent
    whose target the goal names, the step's instruction names, and neither names."""
    counts: dict[str, list[int]] = {}
    for traj in trajs:
        for action, _, goal, step in interaction_naming(traj):
            for key in (action, "all"):
                c = counts.setdefault(key, [0, 0, 0, 0])
                c[0] += 1
                c[1] += goal
                c[2] += step
                c[3] += not (goal or step)
    keys = sorted(k for k in counts if k != "all") + (["all"] if counts else [])
    return [{"action": k, "pairs": counts[k][0], "goal names %": 100.0 * counts[k][1] / counts[k][0],
             "step names %": 100.0 * counts[k][2] / counts[k][0],
             "neither %": 100.0 * counts[k][3] / counts[k][0]} for k in keys]


def tokenize(text: str) -> list[str]:
    """Lowercase word/punctuation tokens (close to revtok's split for these sentences), for stats."""
    return re.findall(r"[a-z0-9]+|[^\sa-z0-9]", text.lower())


__all__ = ["NAMES", "StepInfo", "annotate", "describe_path", "path_segments",
           "names_for", "camel_words", "names_class", "interaction_naming", "naming_table", "tokenize"]
