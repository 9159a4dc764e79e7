"""The object catalogue: ALFRED's classes with their affordances, sizes, shapes and places.

Every class named here is one of `alfred_spec.CLASSES`. A class says what THOR lets the agent
do with it (pickupable, receptacle, openable, toggleable, sliceable), which of ALFRED's three
state hooks apply (heated in a Microwave, cooled in a Fridge, cleaned in a SinkBasin), its
rough size in metres, the primitive the renderer draws it with, the receptacle classes it may
be put in, and the room kinds it appears in. Scenes, world rules and the renderer all read
this table; nothing else defines affordances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from moca_jax import alfred_spec

KITCHEN, LIVING, BEDROOM, BATHROOM = "kitchen", "living_room", "bedroom", "bathroom"
ALL_ROOMS = (KITCHEN, LIVING, BEDROOM, BATHROOM)

# Primitive shapes the renderer knows (see render.py).
SHAPES = ("box", "sphere", "cylinder", "disc", "cone", "thin", "slab", "basin", "quad")


@dataclass(frozen=True)
class ObjectClass:
    """Static facts about one ALFRED object class."""

    name: str
    size: tuple[float, float, float]  # (x width, y height, z depth) in metres, facing +z
    shape: str  # one of SHAPES
    colour: tuple[int, int, int]  # base RGB; scenes jitter it so colour is not a class key
    pickupable: bool = False
    receptacle: bool = False
    openable: bool = False
    toggleable: bool = False
    sliceable: bool = False
    heatable: bool = False  # counts as heated when inside a Microwave that is toggled on
    coolable: bool = False  # counts as cooled when inside a Fridge that is closed
    cleanable: bool = False  # counts as cleaned when in a SinkBasin whose Faucet is turned on
    dirtyable: bool = False  # may start dirty (ALFRED's dirty_and_empty)
    receptacles: tuple[str, ...] = ()  # receptacle classes this (pickupable) class may be put in
    rooms: tuple[str, ...] = ()
    # Containers: objects inside are hidden while closed (a receptacle that is openable).
    # Slicing: the class of the pieces and how many (Apple -> 3 x AppleSliced, Egg -> EggCracked).
    slice_class: str = ""
    n_slices: int = 0
    # A receptacle holds objects on its top surface ('top') or in its interior ('inside').
    holds: str = "top"
    # Fixtures are placed by the room layout and never move; wall-mounted ones hang on a wall.
    fixture: bool = False
    wall: bool = False
    on_floor: bool = True  # standing objects; False = placed on another object by the layout
    # Where things rest: height of the support surface as a fraction of the object's height
    # (1.0 = its top; a sofa's seat is lower) and the depth at the back kept free (a backrest).
    surface_frac: float = 1.0
    back: float = 0.0
    capacity: int = 0  # most objects it holds at once (0 = as many as fit)

    def room(self, n_contents: int) -> float:
        """How many more objects it takes, by its capacity, holding `n_contents` (inf: only
        space limits it): the one capacity rule of the world, the scene generator, the task
        sampler and the expert."""
        return math.inf if not self.capacity else self.capacity - n_contents

    @property
    def interactable(self) -> bool:
        """ALFRED's va_interact keeps only pickupable/receptacle/openable/toggleable/sliceable ids."""
        return self.pickupable or self.receptacle or self.openable or self.toggleable or self.sliceable

    @property
    def container(self) -> bool:
        """An openable receptacle: its contents are hidden while it is closed."""
        return self.receptacle and self.openable


CATALOGUE: dict[str, ObjectClass] = {}


def _add(name, size, shape, colour, **kw) -> None:
    if name not in alfred_spec.CLASS_TO_ID:
        raise AssertionError(f"objects.py: {name!r} is not one of alfred_spec.CLASSES")
    if name in CATALOGUE:
        raise AssertionError(f"objects.py: {name!r} defined twice")
    CATALOGUE[name] = ObjectClass(name=name, size=tuple(float(s) for s in size), shape=shape,
                                  colour=tuple(colour), **kw)


# ---------------------------------------------------------------------------------------------
# receptacle groups (where small things go), in the spirit of ALFRED's VAL_RECEPTACLE_OBJECTS

K_TOPS = ("CounterTop", "DiningTable", "SideTable", "Shelf")
L_TOPS = ("CoffeeTable", "SideTable", "DiningTable", "TVStand", "Shelf", "Dresser", "Desk", "Ottoman")
B_TOPS = ("Desk", "Dresser", "SideTable", "Shelf", "Bed")
T_TOPS = ("CounterTop", "Shelf", "Toilet", "Cabinet", "Drawer")
SEATS = ("Sofa", "ArmChair", "Bed")
FOOD_RECEPS = K_TOPS + ("Plate", "Bowl", "Pot", "Pan", "Fridge", "Microwave", "SinkBasin", "GarbageCan")
DISH_RECEPS = K_TOPS + ("Fridge", "Microwave", "SinkBasin", "Cabinet")
UTENSIL_RECEPS = K_TOPS + ("Drawer", "SinkBasin", "Plate", "Bowl", "Pot", "Pan", "Mug", "Cup")
SMALL_ROOM_RECEPS = L_TOPS + B_TOPS + ("Drawer", "Box", "Safe", "Mug", "Bowl", "Cup")
DESK_RECEPS = ("Desk", "Dresser", "SideTable", "Shelf", "Drawer", "Box", "Mug", "Bowl", "Cup",
               "CoffeeTable", "DiningTable", "TVStand")

# ---------------------------------------------------------------------------------------------
# pickupable objects

# food (sliceable ones become <Class>Sliced pieces)
_add("Apple", (0.09, 0.09, 0.09), "sphere", (200, 30, 35), pickupable=True, sliceable=True,
     heatable=True, coolable=True, cleanable=True, receptacles=FOOD_RECEPS, rooms=(KITCHEN,),
     slice_class="AppleSliced", n_slices=3)
_add("Tomato", (0.09, 0.08, 0.09), "sphere", (225, 55, 30), pickupable=True, sliceable=True,
     heatable=True, coolable=True, cleanable=True, receptacles=FOOD_RECEPS, rooms=(KITCHEN,),
     slice_class="TomatoSliced", n_slices=3)
_add("Potato", (0.11, 0.08, 0.08), "sphere", (165, 120, 70), pickupable=True, sliceable=True,
     heatable=True, coolable=True, cleanable=True, receptacles=FOOD_RECEPS, rooms=(KITCHEN,),
     slice_class="PotatoSliced", n_slices=3)
_add("Lettuce", (0.16, 0.14, 0.16), "sphere", (90, 175, 60), pickupable=True, sliceable=True,
     coolable=True, cleanable=True, receptacles=FOOD_RECEPS, rooms=(KITCHEN,),
     slice_class="LettuceSliced", n_slices=3)
_add("Bread", (0.26, 0.13, 0.12), "box", (190, 135, 70), pickupable=True, sliceable=True,
     heatable=True, coolable=True, receptacles=FOOD_RECEPS, rooms=(KITCHEN,),
     slice_class="BreadSliced", n_slices=3)
_add("Egg", (0.05, 0.07, 0.05), "sphere", (240, 230, 205), pickupable=True, sliceable=True,
     heatable=True, coolable=True, cleanable=True, receptacles=FOOD_RECEPS, rooms=(KITCHEN,),
     slice_class="EggCracked", n_slices=1)
_SLICE_RECEPS = FOOD_RECEPS
_add("AppleSliced", (0.08, 0.08, 0.03), "disc", (235, 225, 170), pickupable=True, heatable=True,
     coolable=True, cleanable=True, receptacles=_SLICE_RECEPS, rooms=(KITCHEN,))
_add("TomatoSliced", (0.08, 0.02, 0.08), "disc", (230, 70, 50), pickupable=True, heatable=True,
     coolable=True, cleanable=True, receptacles=_SLICE_RECEPS, rooms=(KITCHEN,))
_add("PotatoSliced", (0.09, 0.02, 0.07), "disc", (230, 210, 150), pickupable=True, heatable=True,
     coolable=True, cleanable=True, receptacles=_SLICE_RECEPS, rooms=(KITCHEN,))
_add("LettuceSliced", (0.14, 0.03, 0.10), "disc", (140, 200, 90), pickupable=True, coolable=True,
     cleanable=True, receptacles=_SLICE_RECEPS, rooms=(KITCHEN,))
_add("BreadSliced", (0.11, 0.11, 0.03), "box", (215, 170, 105), pickupable=True, heatable=True,
     coolable=True, receptacles=_SLICE_RECEPS, rooms=(KITCHEN,))
_add("EggCracked", (0.07, 0.02, 0.07), "disc", (250, 200, 60), pickupable=True, heatable=True,
     coolable=True, receptacles=_SLICE_RECEPS, rooms=(KITCHEN,))

# dishware and cookware (Bowl, Cup, Mug, Pan, Plate, Pot are ALFRED's movable receptacles)
_add("Mug", (0.09, 0.10, 0.09), "cylinder", (70, 110, 170), pickupable=True, receptacle=True,
     heatable=True, coolable=True, cleanable=True, dirtyable=True,
     receptacles=DISH_RECEPS + ("CoffeeMachine", "Desk", "SideTable", "Dresser", "CoffeeTable"),
     rooms=(KITCHEN, BEDROOM, LIVING), capacity=1)
_add("Cup", (0.08, 0.12, 0.08), "cylinder", (150, 190, 210), pickupable=True, receptacle=True,
     heatable=True, coolable=True, cleanable=True, dirtyable=True,
     receptacles=DISH_RECEPS + ("Desk", "SideTable"), rooms=(KITCHEN, BEDROOM), capacity=1)
_add("Bowl", (0.17, 0.07, 0.17), "basin", (200, 200, 190), pickupable=True, receptacle=True,
     heatable=True, coolable=True, cleanable=True, dirtyable=True,
     receptacles=DISH_RECEPS + ("Desk", "Dresser", "SideTable", "CoffeeTable", "TVStand"),
     rooms=(KITCHEN, LIVING, BEDROOM), capacity=2)
_add("Plate", (0.24, 0.03, 0.24), "disc", (235, 235, 230), pickupable=True, receptacle=True,
     heatable=True, coolable=True, cleanable=True, dirtyable=True,
     receptacles=DISH_RECEPS + ("CoffeeTable",), rooms=(KITCHEN, LIVING), capacity=2)
_add("Pot", (0.26, 0.16, 0.26), "basin", (95, 95, 100), pickupable=True, receptacle=True,
     coolable=True, cleanable=True, dirtyable=True,
     receptacles=K_TOPS + ("StoveBurner", "Fridge", "SinkBasin", "Cabinet"), rooms=(KITCHEN,), capacity=2)
_add("Pan", (0.30, 0.06, 0.30), "basin", (45, 45, 50), pickupable=True, receptacle=True,
     coolable=True, cleanable=True, dirtyable=True,
     receptacles=K_TOPS + ("StoveBurner", "Fridge", "SinkBasin", "Cabinet"), rooms=(KITCHEN,), capacity=2)
_add("Kettle", (0.20, 0.22, 0.16), "cylinder", (180, 60, 40), pickupable=True, cleanable=True,
     receptacles=K_TOPS + ("StoveBurner", "SinkBasin", "Cabinet"), rooms=(KITCHEN,))
# utensils
_add("Knife", (0.03, 0.02, 0.30), "thin", (190, 195, 200), pickupable=True, cleanable=True,
     receptacles=UTENSIL_RECEPS, rooms=(KITCHEN,))
_add("ButterKnife", (0.02, 0.015, 0.22), "thin", (205, 205, 210), pickupable=True, cleanable=True,
     receptacles=UTENSIL_RECEPS, rooms=(KITCHEN,))
_add("Fork", (0.03, 0.015, 0.19), "thin", (185, 185, 195), pickupable=True, cleanable=True,
     receptacles=UTENSIL_RECEPS, rooms=(KITCHEN,))
_add("Spoon", (0.04, 0.015, 0.18), "thin", (175, 180, 185), pickupable=True, cleanable=True,
     receptacles=UTENSIL_RECEPS, rooms=(KITCHEN,))
_add("Spatula", (0.07, 0.02, 0.32), "thin", (40, 40, 40), pickupable=True, cleanable=True,
     receptacles=UTENSIL_RECEPS, rooms=(KITCHEN,))
_add("Ladle", (0.08, 0.05, 0.30), "thin", (150, 150, 160), pickupable=True, cleanable=True,
     receptacles=UTENSIL_RECEPS, rooms=(KITCHEN,))
_add("DishSponge", (0.10, 0.04, 0.07), "box", (245, 205, 40), pickupable=True, cleanable=True,
     receptacles=K_TOPS + ("SinkBasin", "Bowl", "Plate", "Cabinet", "Drawer"), rooms=(KITCHEN,))
_add("SaltShaker", (0.04, 0.10, 0.04), "cylinder", (235, 235, 235), pickupable=True,
     receptacles=K_TOPS + ("Cabinet", "Drawer"), rooms=(KITCHEN,))
_add("PepperShaker", (0.04, 0.10, 0.04), "cylinder", (40, 35, 35), pickupable=True,
     receptacles=K_TOPS + ("Cabinet", "Drawer"), rooms=(KITCHEN,))
_add("WineBottle", (0.08, 0.32, 0.08), "cone", (60, 20, 40), pickupable=True, coolable=True,
     receptacles=K_TOPS + ("Fridge", "Cabinet", "GarbageCan"), rooms=(KITCHEN, LIVING))
_add("Glassbottle", (0.07, 0.26, 0.07), "cone", (80, 150, 90), pickupable=True, coolable=True,
     receptacles=K_TOPS + ("Fridge", "Cabinet", "GarbageCan"), rooms=(KITCHEN,))
_add("PaperTowelRoll", (0.12, 0.24, 0.12), "cylinder", (245, 245, 240), pickupable=True,
     receptacles=K_TOPS + ("Cabinet", "Drawer", "GarbageCan"), rooms=(KITCHEN, BATHROOM))
# living room / bedroom small things
_add("RemoteControl", (0.05, 0.02, 0.17), "box", (30, 30, 35), pickupable=True,
     receptacles=SMALL_ROOM_RECEPS + SEATS, rooms=(LIVING, BEDROOM))
_add("KeyChain", (0.06, 0.02, 0.05), "box", (200, 170, 60), pickupable=True,
     receptacles=SMALL_ROOM_RECEPS + SEATS, rooms=(LIVING, BEDROOM))
_add("CreditCard", (0.09, 0.01, 0.055), "box", (40, 90, 170), pickupable=True,
     receptacles=SMALL_ROOM_RECEPS + SEATS, rooms=(LIVING, BEDROOM))
_add("Watch", (0.05, 0.02, 0.05), "disc", (150, 120, 40), pickupable=True,
     receptacles=SMALL_ROOM_RECEPS, rooms=(LIVING, BEDROOM))
_add("CellPhone", (0.07, 0.015, 0.14), "box", (25, 25, 30), pickupable=True,
     receptacles=SMALL_ROOM_RECEPS + SEATS, rooms=(LIVING, BEDROOM))
_add("Pen", (0.015, 0.015, 0.14), "thin", (30, 50, 160), pickupable=True,
     receptacles=DESK_RECEPS, rooms=(BEDROOM, LIVING))
_add("Pencil", (0.015, 0.015, 0.17), "thin", (240, 190, 40), pickupable=True,
     receptacles=DESK_RECEPS, rooms=(BEDROOM, LIVING))
_add("CD", (0.12, 0.005, 0.12), "disc", (200, 205, 215), pickupable=True,
     receptacles=DESK_RECEPS, rooms=(BEDROOM,))
_add("Book", (0.17, 0.04, 0.24), "box", (140, 40, 40), pickupable=True,
     receptacles=L_TOPS + B_TOPS + SEATS, rooms=(LIVING, BEDROOM))
_add("Newspaper", (0.30, 0.01, 0.22), "box", (215, 215, 205), pickupable=True,
     receptacles=L_TOPS + SEATS + ("GarbageCan",), rooms=(LIVING,))
_add("Laptop", (0.34, 0.03, 0.24), "slab", (60, 60, 70), pickupable=True, openable=True,
     toggleable=True, receptacles=("Desk", "Bed", "Sofa", "ArmChair", "CoffeeTable", "DiningTable",
                                   "SideTable", "Dresser", "Ottoman"), rooms=(LIVING, BEDROOM))
_add("AlarmClock", (0.14, 0.11, 0.07), "box", (60, 60, 60), pickupable=True,
     receptacles=("Desk", "Dresser", "SideTable", "Shelf"), rooms=(BEDROOM,))
_add("Pillow", (0.45, 0.14, 0.35), "box", (210, 210, 235), pickupable=True,
     receptacles=SEATS + ("Ottoman",), rooms=(LIVING, BEDROOM))
_add("TeddyBear", (0.25, 0.30, 0.18), "cone", (160, 110, 60), pickupable=True,
     receptacles=("Bed", "Sofa", "ArmChair", "Dresser", "Shelf", "Desk"), rooms=(BEDROOM,))
_add("BaseballBat", (0.06, 0.06, 0.84), "thin", (180, 140, 90), pickupable=True,
     receptacles=("Bed", "Desk", "Dresser"), rooms=(BEDROOM,))
_add("TennisRacket", (0.28, 0.03, 0.68), "slab", (40, 160, 80), pickupable=True,
     receptacles=("Bed", "Desk", "Dresser"), rooms=(BEDROOM,))
_add("BasketBall", (0.24, 0.24, 0.24), "sphere", (220, 110, 30), pickupable=True,
     receptacles=("Bed", "Sofa", "ArmChair"), rooms=(BEDROOM, LIVING))
_add("Boots", (0.14, 0.30, 0.28), "box", (90, 60, 40), pickupable=True,
     receptacles=("Shelf", "Dresser"), rooms=(BEDROOM, LIVING))
_add("Statue", (0.12, 0.28, 0.12), "cone", (175, 175, 170), pickupable=True,
     receptacles=L_TOPS + ("Box",), rooms=(LIVING,))
_add("Vase", (0.13, 0.26, 0.13), "cone", (70, 150, 170), pickupable=True,
     receptacles=L_TOPS + K_TOPS + ("Box",), rooms=(LIVING, KITCHEN))
_add("TissueBox", (0.24, 0.11, 0.12), "box", (120, 180, 220), pickupable=True,
     receptacles=L_TOPS + B_TOPS + T_TOPS + ("Box",), rooms=(LIVING, BEDROOM, BATHROOM))
_add("WateringCan", (0.32, 0.24, 0.14), "cylinder", (60, 140, 60), pickupable=True,
     receptacles=L_TOPS, rooms=(LIVING,))
# bathroom
_add("SoapBar", (0.09, 0.04, 0.06), "box", (240, 180, 200), pickupable=True, cleanable=True,
     receptacles=T_TOPS + ("SinkBasin", "BathtubBasin", "GarbageCan"), rooms=(BATHROOM,))
_add("SoapBottle", (0.08, 0.20, 0.08), "cone", (120, 200, 170), pickupable=True,
     receptacles=T_TOPS + ("GarbageCan", "BathtubBasin") + K_TOPS, rooms=(BATHROOM, KITCHEN))
_add("ToiletPaper", (0.11, 0.11, 0.11), "cylinder", (250, 250, 250), pickupable=True,
     receptacles=T_TOPS + ("ToiletPaperHanger", "GarbageCan"), rooms=(BATHROOM,))
_add("SprayBottle", (0.09, 0.25, 0.07), "cone", (80, 120, 220), pickupable=True,
     receptacles=T_TOPS + ("GarbageCan",), rooms=(BATHROOM,))
_add("ScrubBrush", (0.10, 0.30, 0.10), "cone", (200, 70, 60), pickupable=True,
     receptacles=T_TOPS, rooms=(BATHROOM,))
_add("Plunger", (0.13, 0.42, 0.13), "cone", (170, 40, 40), pickupable=True,
     receptacles=("CounterTop", "Cabinet"), rooms=(BATHROOM,))
_add("Cloth", (0.22, 0.02, 0.22), "box", (110, 190, 230), pickupable=True, cleanable=True,
     receptacles=T_TOPS + ("SinkBasin", "BathtubBasin", "GarbageCan"), rooms=(BATHROOM,))
_add("HandTowel", (0.30, 0.30, 0.02), "quad", (225, 120, 140), pickupable=True,
     receptacles=("HandTowelHolder", "CounterTop", "Cabinet"), rooms=(BATHROOM,))
_add("Towel", (0.50, 0.60, 0.02), "quad", (245, 245, 235), pickupable=True,
     receptacles=("TowelHolder", "CounterTop", "Cabinet"), rooms=(BATHROOM,))
_add("Candle", (0.07, 0.13, 0.07), "cylinder", (240, 220, 170), pickupable=True, toggleable=True,
     receptacles=T_TOPS + L_TOPS, rooms=(BATHROOM, LIVING))
# pickupable containers
_add("Box", (0.36, 0.22, 0.28), "box", (175, 130, 80), pickupable=True, receptacle=True,
     openable=True, holds="inside",
     receptacles=("Sofa", "ArmChair", "CoffeeTable", "SideTable", "DiningTable", "Desk", "Bed", "Dresser",
                  "Ottoman"), rooms=(LIVING, BEDROOM), capacity=3)

# ---------------------------------------------------------------------------------------------
# receptacles and fixtures placed by the layout

_add("CounterTop", (1.0, 0.92, 0.62), "box", (200, 195, 185), receptacle=True, fixture=True,
     rooms=(KITCHEN, BATHROOM))
_add("DiningTable", (1.2, 0.76, 0.8), "slab", (140, 90, 55), receptacle=True, fixture=True,
     rooms=(KITCHEN, LIVING))
_add("SideTable", (0.5, 0.62, 0.45), "slab", (150, 110, 70), receptacle=True, fixture=True,
     rooms=(KITCHEN, LIVING, BEDROOM))
_add("CoffeeTable", (1.0, 0.42, 0.55), "slab", (120, 80, 50), receptacle=True, fixture=True,
     rooms=(LIVING,))
_add("Shelf", (0.8, 1.1, 0.35), "box", (160, 120, 80), receptacle=True, fixture=True,
     rooms=ALL_ROOMS)
_add("Cabinet", (0.6, 0.82, 0.55), "box", (170, 130, 90), receptacle=True, openable=True,
     holds="inside", fixture=True, rooms=(KITCHEN, BATHROOM, LIVING))
_add("Drawer", (0.5, 0.2, 0.45), "box", (175, 135, 95), receptacle=True, openable=True,
     holds="inside", fixture=True, on_floor=False, rooms=(KITCHEN, BEDROOM, BATHROOM, LIVING))
_add("Fridge", (0.8, 1.8, 0.75), "box", (225, 225, 225), receptacle=True, openable=True,
     holds="inside", fixture=True, rooms=(KITCHEN,), surface_frac=0.45)
_add("Microwave", (0.52, 0.3, 0.38), "box", (50, 50, 55), receptacle=True, openable=True,
     toggleable=True, holds="inside", fixture=True, on_floor=False, rooms=(KITCHEN,), capacity=2)
_add("StoveBurner", (0.26, 0.02, 0.26), "disc", (30, 30, 30), receptacle=True, fixture=True,
     on_floor=False, rooms=(KITCHEN,), capacity=1)
_add("StoveKnob", (0.05, 0.05, 0.03), "disc", (200, 200, 200), toggleable=True, fixture=True,
     on_floor=False, rooms=(KITCHEN,))
_add("Sink", (0.7, 0.92, 0.62), "box", (205, 205, 210), receptacle=False, fixture=True,
     rooms=(KITCHEN, BATHROOM))
_add("SinkBasin", (0.5, 0.16, 0.4), "basin", (190, 195, 200), receptacle=True, holds="inside",
     fixture=True, on_floor=False, rooms=(KITCHEN, BATHROOM))
_add("Faucet", (0.06, 0.25, 0.14), "cone", (190, 190, 195), toggleable=True, fixture=True,
     on_floor=False, rooms=(KITCHEN, BATHROOM))
_add("CoffeeMachine", (0.3, 0.38, 0.3), "box", (40, 30, 30), receptacle=True, toggleable=True,
     fixture=True, on_floor=False, rooms=(KITCHEN,), capacity=1)
_add("Toaster", (0.28, 0.2, 0.18), "box", (190, 190, 195), receptacle=False, toggleable=True,
     fixture=True, on_floor=False, rooms=(KITCHEN,))
_add("GarbageCan", (0.35, 0.45, 0.35), "cylinder", (90, 100, 95), receptacle=True,
     holds="inside", fixture=True, rooms=ALL_ROOMS)
_add("Sofa", (2.0, 0.8, 0.9), "box", (90, 80, 140), receptacle=True, fixture=True, rooms=(LIVING,),
     surface_frac=0.55, back=0.25)
_add("ArmChair", (0.9, 0.85, 0.85), "box", (140, 60, 60), receptacle=True, fixture=True,
     rooms=(LIVING, BEDROOM), surface_frac=0.53, back=0.25)
_add("Ottoman", (0.6, 0.42, 0.6), "box", (110, 90, 70), receptacle=True, fixture=True,
     rooms=(LIVING,))
# ALFRED's bathroom cart (FloorPlan401's): only in the floor plans rebuilt from ALFRED's files,
# no room of the procedural layouts has one
_add("Cart", (0.6, 0.9, 0.45), "box", (150, 150, 160), receptacle=True, fixture=True, rooms=())
_add("TVStand", (1.3, 0.5, 0.45), "box", (70, 55, 45), receptacle=True, fixture=True,
     rooms=(LIVING, BEDROOM))
_add("Television", (1.0, 0.6, 0.08), "slab", (20, 20, 25), toggleable=True, fixture=True,
     on_floor=False, rooms=(LIVING, BEDROOM))
_add("Bed", (1.5, 0.9, 2.0), "box", (230, 225, 215), receptacle=True, fixture=True,
     rooms=(BEDROOM,), surface_frac=0.62, back=0.1)
_add("Desk", (1.2, 0.76, 0.6), "slab", (150, 115, 75), receptacle=True, fixture=True,
     rooms=(BEDROOM, LIVING))
_add("Dresser", (1.1, 0.9, 0.5), "box", (130, 85, 50), receptacle=True, fixture=True,
     rooms=(BEDROOM, LIVING))
_add("Safe", (0.45, 0.45, 0.45), "box", (80, 85, 90), receptacle=True, openable=True,
     holds="inside", fixture=True, rooms=(BEDROOM, LIVING), capacity=3)
_add("LaundryHamper", (0.45, 0.6, 0.45), "cylinder", (200, 185, 150), receptacle=True,
     holds="inside", fixture=True, rooms=(BEDROOM,))
_add("DeskLamp", (0.2, 0.45, 0.2), "cone", (230, 220, 180), toggleable=True, fixture=True,
     on_floor=False, rooms=(BEDROOM, LIVING))
_add("FloorLamp", (0.4, 1.6, 0.4), "cone", (235, 225, 190), toggleable=True, fixture=True,
     rooms=(LIVING, BEDROOM))
_add("Toilet", (0.45, 0.75, 0.7), "box", (245, 245, 245), receptacle=True, fixture=True,
     rooms=(BATHROOM,), surface_frac=1.0, back=0.0, capacity=2)
_add("Bathtub", (1.6, 0.55, 0.8), "box", (240, 240, 240), receptacle=False, fixture=True,
     rooms=(BATHROOM,))
_add("BathtubBasin", (1.4, 0.4, 0.6), "basin", (225, 230, 235), receptacle=True, holds="inside",
     fixture=True, on_floor=False, rooms=(BATHROOM,))
_add("TowelHolder", (0.6, 0.05, 0.08), "thin", (170, 170, 175), receptacle=True, fixture=True,
     wall=True, rooms=(BATHROOM,), capacity=1)
_add("HandTowelHolder", (0.3, 0.05, 0.08), "thin", (170, 170, 175), receptacle=True,
     fixture=True, wall=True, rooms=(BATHROOM,), capacity=1)
_add("ToiletPaperHanger", (0.16, 0.06, 0.1), "thin", (175, 175, 180), receptacle=True,
     fixture=True, wall=True, rooms=(BATHROOM,), capacity=1)
_add("LightSwitch", (0.09, 0.13, 0.02), "quad", (235, 235, 230), toggleable=True, fixture=True,
     wall=True, rooms=ALL_ROOMS)
# decoration: rendered and segmented (they are MOCA classes) but never interaction targets
_add("Painting", (0.8, 0.6, 0.03), "quad", (150, 100, 160), fixture=True, wall=True,
     rooms=(LIVING, BEDROOM, KITCHEN))
_add("Window", (1.0, 0.9, 0.03), "quad", (170, 210, 240), fixture=True, wall=True, rooms=ALL_ROOMS)
_add("Mirror", (0.6, 0.8, 0.03), "quad", (200, 220, 230), fixture=True, wall=True,
     rooms=(BATHROOM, BEDROOM))
_add("Poster", (0.5, 0.7, 0.02), "quad", (230, 120, 50), fixture=True, wall=True, rooms=(BEDROOM,))
_add("HousePlant", (0.35, 0.7, 0.35), "cone", (50, 130, 50), fixture=True, rooms=(LIVING, KITCHEN))

# ---------------------------------------------------------------------------------------------
# derived views

PICKUPABLE: tuple[str, ...] = tuple(n for n, c in CATALOGUE.items() if c.pickupable)
RECEPTACLES: tuple[str, ...] = tuple(n for n, c in CATALOGUE.items() if c.receptacle)
FIXTURES: tuple[str, ...] = tuple(n for n, c in CATALOGUE.items() if c.fixture)
MOVABLE_RECEPTACLES: tuple[str, ...] = tuple(n for n, c in CATALOGUE.items() if c.pickupable and c.receptacle)
SLICED_CLASSES: tuple[str, ...] = tuple(c.slice_class for c in CATALOGUE.values() if c.slice_class)
KNIVES: tuple[str, ...] = ("Knife", "ButterKnife")  # THOR slices with either
LAMPS: tuple[str, ...] = ("DeskLamp", "FloorLamp")
# Which fixture switches the state hook of which receptacle.
HEAT_RECEPTACLE, COOL_RECEPTACLE, CLEAN_RECEPTACLE = "Microwave", "Fridge", "SinkBasin"


def get(name: str) -> ObjectClass:
    """The catalogue entry of a class; a clear error for classes the simulator does not model."""
    try:
        return CATALOGUE[name]
    except KeyError:
        raise KeyError(f"object class {name!r} is not in the simulator's catalogue "
                       f"(moca_jax/env/objects.py); known: {', '.join(sorted(CATALOGUE))}") from None


def can_hold(receptacle: str, obj: str) -> bool:
    """True when objects of class `obj` may be put in / on a `receptacle` (size aside)."""
    r, o = CATALOGUE.get(receptacle), CATALOGUE.get(obj)
    return bool(r and o and r.receptacle and o.pickupable and receptacle in o.receptacles)


def classes_in_room(room_kind: str) -> tuple[str, ...]:
    return tuple(n for n, c in CATALOGUE.items() if room_kind in c.rooms)


def _check() -> None:
    for c in CATALOGUE.values():
        assert c.shape in SHAPES, c
        for r in c.receptacles:
            assert r in CATALOGUE and CATALOGUE[r].receptacle, (c.name, r)
        if c.slice_class:
            assert c.slice_class in CATALOGUE, c
    assert len(PICKUPABLE) >= 40 and len(RECEPTACLES) + len(FIXTURES) >= 20


_check()
