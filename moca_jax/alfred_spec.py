"""ALFRED's fixed vocabularies: actions, object classes, task types, subgoal types.

This module is the single home of these lists. It holds facts of the benchmark, not project
logic, and imports nothing, so every package (the simulator included) may import it.
"""

from __future__ import annotations

# The 12 low-level actions of ALFRED, exact strings of `discrete_action.action`.
NAV_ACTIONS: tuple[str, ...] = (
    "MoveAhead_25",
    "RotateLeft_90",
    "RotateRight_90",
    "LookUp_15",
    "LookDown_15",
)
INTERACT_ACTIONS: tuple[str, ...] = (
    "PickupObject",
    "PutObject",
    "OpenObject",
    "CloseObject",
    "ToggleObjectOn",
    "ToggleObjectOff",
    "SliceObject",
)
LOW_ACTIONS: tuple[str, ...] = NAV_ACTIONS + INTERACT_ACTIONS

PAD, SEG, STOP = "<<pad>>", "<<seg>>", "<<stop>>"
GOAL = "<<goal>>"
UNK = "<<unk>>"

# The 15-entry low-action vocabulary, in the order MOCA's preprocessing produces it
# (special tokens, then first appearance over ALFRED's splits).
ACTION_VOCAB: tuple[str, ...] = (
    PAD,
    SEG,
    STOP,
    "LookDown_15",
    "MoveAhead_25",
    "RotateLeft_90",
    "PickupObject",
    "SliceObject",
    "LookUp_15",
    "RotateRight_90",
    "OpenObject",
    "PutObject",
    "CloseObject",
    "ToggleObjectOn",
    "ToggleObjectOff",
)
ACTION_TO_ID: dict[str, int] = {a: i for i, a in enumerate(ACTION_VOCAB)}
PAD_ID, SEG_ID, STOP_ID = ACTION_TO_ID[PAD], ACTION_TO_ID[SEG], ACTION_TO_ID[STOP]
assert len(ACTION_VOCAB) == 15 and set(LOW_ACTIONS) <= set(ACTION_VOCAB)

# api_action.action (THOR's name) for each discrete action.
API_ACTION: dict[str, str] = {
    "MoveAhead_25": "MoveAhead",
    "RotateLeft_90": "RotateLeft",
    "RotateRight_90": "RotateRight",
    "LookUp_15": "LookUp",
    "LookDown_15": "LookDown",
    **{a: a for a in INTERACT_ACTIONS},
}


def has_interaction(action: str) -> bool:
    """True for the actions that take a mask (ALFRED's `has_interaction`)."""
    return action in INTERACT_ACTIONS


# MOCA's 119 classes: background, ALFRED's 108 object types, then 10 extra names.
OBJECTS: tuple[str, ...] = (
    "AlarmClock", "Apple", "ArmChair", "BaseballBat", "BasketBall", "Bathtub", "BathtubBasin",
    "Bed", "Blinds", "Book", "Boots", "Bowl", "Box", "Bread", "ButterKnife", "Cabinet", "Candle",
    "Cart", "CD", "CellPhone", "Chair", "Cloth", "CoffeeMachine", "CounterTop", "CreditCard",
    "Cup", "Curtains", "Desk", "DeskLamp", "DishSponge", "Drawer", "Dresser", "Egg", "FloorLamp",
    "Footstool", "Fork", "Fridge", "GarbageCan", "Glassbottle", "HandTowel", "HandTowelHolder",
    "HousePlant", "Kettle", "KeyChain", "Knife", "Ladle", "Laptop", "LaundryHamper",
    "LaundryHamperLid", "Lettuce", "LightSwitch", "Microwave", "Mirror", "Mug", "Newspaper",
    "Ottoman", "Painting", "Pan", "PaperTowel", "PaperTowelRoll", "Pen", "Pencil",
    "PepperShaker", "Pillow", "Plate", "Plunger", "Poster", "Pot", "Potato", "RemoteControl",
    "Safe", "SaltShaker", "ScrubBrush", "Shelf", "ShowerDoor", "ShowerGlass", "Sink",
    "SinkBasin", "SoapBar", "SoapBottle", "Sofa", "Spatula", "Spoon", "SprayBottle", "Statue",
    "StoveBurner", "StoveKnob", "DiningTable", "CoffeeTable", "SideTable", "TeddyBear",
    "Television", "TennisRacket", "TissueBox", "Toaster", "Toilet", "ToiletPaper",
    "ToiletPaperHanger", "ToiletPaperRoll", "Tomato", "Towel", "TowelHolder", "TVStand", "Vase",
    "Watch", "WateringCan", "Window", "WineBottle",
)
EXTRA_CLASSES: tuple[str, ...] = (
    "AppleSliced", "ShowerCurtain", "TomatoSliced", "LettuceSliced", "Lamp", "ShowerHead",
    "EggCracked", "BreadSliced", "PotatoSliced", "Faucet",
)
BACKGROUND = "0"  # MOCA's files name index 0 with the string '0'
CLASSES: tuple[str, ...] = (BACKGROUND,) + OBJECTS + EXTRA_CLASSES
CLASS_TO_ID: dict[str, int] = {c: i for i, c in enumerate(CLASSES)}
assert len(OBJECTS) == 108 and len(CLASSES) == 119 and len(CLASS_TO_ID) == 119


def class_id(name: str) -> int:
    """Index of a class name in the 119-class list; a clear error for unknown names."""
    try:
        return CLASS_TO_ID[name]
    except KeyError:
        raise KeyError(f"unknown object class {name!r}: expected one of MOCA's 119 classes") from None


def class_label_from_object_id(object_id: str) -> str:
    """MOCA's interaction class of an ALFRED objectId.

    `Apple|1|2|3|AppleSliced_0` -> `AppleSliced`, `Sink|..|..|..|SinkBasin` -> `SinkBasin`,
    otherwise the type before the first `|`.
    """
    parts = object_id.split("|")
    if len(parts) >= 5:
        return parts[4].split("_")[0]
    return parts[0]


def interaction_object_id(low_action: dict) -> str:
    """The objectId MOCA labels an interaction (a plan.low_actions entry) with: the receptacle
    for PutObject, else the object."""
    api = low_action["api_action"]
    return api.get("receptacleObjectId", api["objectId"]) if api["action"] == "PutObject" else api["objectId"]


TASK_TYPES: tuple[str, ...] = (
    "pick_and_place_simple",
    "pick_two_obj_and_place",
    "look_at_obj_in_light",
    "pick_clean_then_place_in_recep",
    "pick_heat_then_place_in_recep",
    "pick_cool_then_place_in_recep",
    "pick_and_place_with_movable_recep",
)

# High-level (subgoal) actions of `plan.high_pddl[*].discrete_action.action`.
HIGH_ACTIONS: tuple[str, ...] = (
    "GotoLocation", "PickupObject", "PutObject", "HeatObject", "CoolObject", "CleanObject",
    "SliceObject", "ToggleObject", "NoOp",
)
# The subgoal types that ALFRED's subgoal evaluation reports.
SUBGOAL_TYPES: tuple[str, ...] = (
    "GotoLocation", "PickupObject", "PutObject", "CoolObject", "HeatObject", "CleanObject",
    "SliceObject", "ToggleObject",
)

# ALFRED's scene numbering: kitchens, living rooms, bedrooms, bathrooms.
ROOM_KINDS: dict[str, range] = {
    "kitchen": range(1, 31),
    "living_room": range(201, 231),
    "bedroom": range(301, 331),
    "bathroom": range(401, 431),
}

FRAME_SIZE = 300  # ALFRED's frames and RLE masks are 300x300
MAX_SUBGOALS = 25  # subgoal target = low_to_high_idx / MAX_SUBGOALS
