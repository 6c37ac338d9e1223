"""Things on the table: what they look like and how they are added to a scene.

Every entity is one MuJoCo body named ``entity/<name>``; its geoms are what the
segmentation ground truth counts as that entity. Shapes are built from
primitives so that nothing is downloaded; each category has its own colour
and silhouette so that it is recognisable at 224 px.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

BODY_PREFIX = "entity/"

SPHERE, CAPSULE, ELLIPSOID, CYLINDER, BOX = (
    mujoco.mjtGeom.mjGEOM_SPHERE,
    mujoco.mjtGeom.mjGEOM_CAPSULE,
    mujoco.mjtGeom.mjGEOM_ELLIPSOID,
    mujoco.mjtGeom.mjGEOM_CYLINDER,
    mujoco.mjtGeom.mjGEOM_BOX,
)


@dataclass(frozen=True)
class Part:
    """One primitive geom in the entity's frame (z up, resting on z = 0)."""

    type: int
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    euler: tuple[float, float, float] = (0.0, 0.0, 0.0)
    material: str | None = None
    collide: bool = True


@dataclass(frozen=True)
class Entity:
    """A named thing in the scene and the attributes instructions refer to."""

    name: str
    kind: str  # item | receptacle | block | slot | base | peg | fixture
    parts: tuple[Part, ...]
    attrs: dict = field(default_factory=dict, hash=False, compare=False)
    movable: bool = True
    mass: float = 0.05
    grasp_width: float = 0.0  # extent across the fingers when grasped at yaw 0
    height: float = 0.0  # top of the entity above its base
    # One convex collision shape for a multi-part movable object (drawn invisibly):
    # several small contacts squeezed between two pads pump energy into the object.
    collider: Part | None = None
    # 2-D texture (H x W x 3 uint8) drawn on the part whose material is "texture"
    texture: np.ndarray | None = field(default=None, hash=False, compare=False)

    @property
    def body(self) -> str:
        return BODY_PREFIX + self.name


def _rgb(hexcode: str, a: float = 1.0) -> tuple[float, float, float, float]:
    h = hexcode.lstrip("#")
    return (int(h[0:2], 16) / 255, int(h[2:4], 16) / 255, int(h[4:6], 16) / 255, a)


def _axis_quat(axis: int, angle: float) -> np.ndarray:
    q = np.zeros(4)
    q[0] = np.cos(angle / 2)
    q[1 + axis] = np.sin(angle / 2)
    return q


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def euler_quat(euler) -> list[float]:
    """MuJoCo's default intrinsic x-y-z Euler angles -> (w, x, y, z) quaternion."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for axis, angle in enumerate(euler):
        q = _qmul(q, _axis_quat(axis, float(angle)))
    return list(q)


def add_entity(spec: mujoco.MjSpec, entity: Entity, pos, yaw: float = 0.0) -> None:
    """Add ``entity`` to ``spec`` at world ``pos`` with heading ``yaw`` (radians)."""
    body = spec.worldbody.add_body(name=entity.body, pos=list(pos), quat=euler_quat((0, 0, yaw)))
    material = None
    if entity.texture is not None:
        img = np.ascontiguousarray(entity.texture, dtype=np.uint8)
        tex = spec.add_texture(
            name=f"{entity.body}/tex",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            width=img.shape[1],
            height=img.shape[0],
            nchannel=3,
        )
        tex.data = img.tobytes()
        mat = spec.add_material(name=f"{entity.body}/mat")
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
        material = mat.name
    if entity.movable:
        body.add_freejoint(name=entity.body + "/free")
        # The robot model computes inertia from geom groups 4-5 only; be explicit.
        extent = max(max(p.size) for p in entity.parts)
        body.explicitinertial = True
        body.mass = entity.mass
        body.inertia = [0.4 * entity.mass * extent**2] * 3
        body.ipos = [0.0, 0.0, entity.height / 2]
    for i, part in enumerate(entity.parts):
        geom = body.add_geom(
            name=f"{entity.body}/{i}",
            type=part.type,
            size=list(part.size) + [0.0] * (3 - len(part.size)),
            pos=list(part.pos),
            rgba=list(part.rgba),
            quat=euler_quat(part.euler),
        )
        if part.material == "texture":
            geom.material = material
        elif part.material:
            geom.material = part.material
        if not part.collide or entity.collider is not None:
            geom.contype = 0
            geom.conaffinity = 0
        else:
            # condim 6 adds rolling friction: round fruit should not roll away
            geom.condim = 6
            geom.friction = [1.2, 0.01, 0.01]
    if entity.collider is not None:
        c = entity.collider
        body.add_geom(
            name=f"{entity.body}/collider",
            type=c.type,
            size=list(c.size) + [0.0] * (3 - len(c.size)),
            pos=list(c.pos),
            quat=euler_quat(c.euler),
            group=3,
            condim=6,
            friction=[1.2, 0.01, 0.01],
        )


# ---------------------------------------------------------------- sorting items
# Each item: parts, grasp width (across the fingers), height, category.


def _round(r: float, color: str, z: float | None = None) -> Part:
    return Part(SPHERE, (r,), (0, 0, r if z is None else z), _rgb(color))


def _stem(z: float, color: str = "#5b3a1a", h: float = 0.006) -> Part:
    return Part(CYLINDER, (0.0025, h), (0, 0, z + h), _rgb(color), collide=False)


def _leaf(z: float, color: str = "#2e8b22", dx: float = 0.007) -> Part:
    return Part(
        ELLIPSOID, (0.009, 0.004, 0.002), (dx, 0, z), _rgb(color), (0, 0.4, 0), collide=False
    )


def _long(length: float, r: float, color: str) -> Part:
    # a capsule lying along the entity's y axis, so yaw 0 grasps across it
    return Part(CAPSULE, (r, length / 2), (0, 0, r), _rgb(color), (np.pi / 2, 0, 0))


def _item_shapes() -> dict[str, tuple[tuple[Part, ...], float, float]]:
    s: dict[str, tuple[tuple[Part, ...], float, float]] = {}
    # fruits
    s["apple"] = ((_round(0.021, "#c8102e"), _stem(0.04), _leaf(0.046)), 0.042, 0.046)
    s["orange"] = ((_round(0.022, "#ff8c00"), _leaf(0.044, dx=0.004)), 0.044, 0.044)
    s["banana"] = (
        (
            # straight collision body across which the fingers close; a bent tip for looks
            Part(CAPSULE, (0.012, 0.028), (0, 0, 0.012), _rgb("#ffe135"), (np.pi / 2, 0, 0)),
            Part(
                CAPSULE,
                (0.009, 0.012),
                (0.006, 0.038, 0.013),
                _rgb("#ffe135"),
                (np.pi / 2, 0.6, 0),
                collide=False,
            ),
            Part(SPHERE, (0.005,), (0.014, 0.05, 0.014), _rgb("#4a3b1a"), collide=False),
        ),
        0.024,
        0.024,
    )
    s["pear"] = (
        (_round(0.02, "#c9d33a"), _round(0.013, "#c9d33a", 0.038), _stem(0.05)),
        0.04,
        0.056,
    )
    s["lemon"] = (
        (Part(ELLIPSOID, (0.018, 0.027, 0.018), (0, 0, 0.018), _rgb("#fff44f")),),
        0.036,
        0.036,
    )
    s["grapes"] = (
        (
            *(
                Part(SPHERE, (0.009,), (dx, dy, 0.009 + dz), _rgb("#6f2da8"))
                for dx, dy, dz in [
                    (0, 0, 0),
                    (0.011, 0.006, 0),
                    (-0.011, 0.006, 0),
                    (0, 0.014, 0),
                    (0.006, -0.011, 0),
                    (-0.006, -0.011, 0),
                    (0, 0.004, 0.012),
                ]
            ),
            _stem(0.03, "#3d6b1f"),
        ),
        0.04,
        0.03,
    )
    s["peach"] = ((_round(0.021, "#ffb07c"), _leaf(0.043)), 0.042, 0.043)
    s["kiwi"] = (
        (Part(ELLIPSOID, (0.018, 0.024, 0.017), (0, 0, 0.017), _rgb("#8b6b3d")),),
        0.036,
        0.034,
    )
    s["plum"] = ((_round(0.018, "#5e1a4d"), _stem(0.036)), 0.036, 0.04)
    s["watermelon"] = (
        (
            Part(ELLIPSOID, (0.02, 0.028, 0.02), (0, 0, 0.02), _rgb("#1f7a1f")),
            Part(BOX, (0.0035, 0.028, 0.021), (0.0, 0, 0.02), _rgb("#9acd32"), collide=False),
        ),
        0.04,
        0.04,
    )
    # vegetables
    s["carrot"] = (
        (
            Part(CAPSULE, (0.012, 0.035), (0, 0, 0.012), _rgb("#ed7014"), (np.pi / 2, 0, 0)),
            Part(
                ELLIPSOID, (0.004, 0.012, 0.006), (0, 0.052, 0.014), _rgb("#2e8b22"), collide=False
            ),
        ),
        0.024,
        0.024,
    )
    s["eggplant"] = (
        (
            Part(ELLIPSOID, (0.017, 0.036, 0.017), (0, 0, 0.017), _rgb("#3b0a45")),
            Part(CYLINDER, (0.008, 0.006), (0, 0.038, 0.017), _rgb("#2e6b1f"), (np.pi / 2, 0, 0)),
        ),
        0.034,
        0.034,
    )
    s["broccoli"] = (
        (
            Part(CYLINDER, (0.008, 0.012), (0, 0, 0.012), _rgb("#9acd60")),
            Part(SPHERE, (0.014,), (0, 0, 0.03), _rgb("#1f6e1f")),
            Part(SPHERE, (0.011,), (0.011, 0.004, 0.026), _rgb("#1f6e1f")),
            Part(SPHERE, (0.011,), (-0.011, -0.004, 0.026), _rgb("#1f6e1f")),
        ),
        0.04,
        0.044,
    )
    s["corn"] = (
        (
            Part(CAPSULE, (0.013, 0.033), (0, 0, 0.013), _rgb("#f4c430"), (np.pi / 2, 0, 0)),
            Part(
                ELLIPSOID,
                (0.006, 0.03, 0.004),
                (0.012, -0.01, 0.012),
                _rgb("#6b8e23"),
                collide=False,
            ),
        ),
        0.026,
        0.026,
    )
    s["cucumber"] = (
        (Part(CAPSULE, (0.013, 0.033), (0, 0, 0.013), _rgb("#1d5e20"), (np.pi / 2, 0, 0)),),
        0.026,
        0.026,
    )
    s["cabbage"] = ((_round(0.022, "#a8d08d"), _round(0.012, "#d9ecc8", 0.036)), 0.044, 0.048)
    s["potato"] = (
        (Part(ELLIPSOID, (0.018, 0.027, 0.016), (0, 0, 0.016), _rgb("#b08850")),),
        0.036,
        0.032,
    )
    s["onion"] = (
        (
            _round(0.019, "#e8d5b0"),
            Part(CAPSULE, (0.003, 0.006), (0, 0, 0.042), _rgb("#a0522d"), collide=False),
        ),
        0.038,
        0.048,
    )
    s["radish"] = (
        (
            _round(0.016, "#e0307a"),
            Part(ELLIPSOID, (0.004, 0.01, 0.012), (0, 0, 0.042), _rgb("#2e8b22"), collide=False),
        ),
        0.032,
        0.052,
    )
    s["bell_pepper"] = (
        (
            Part(BOX, (0.018, 0.018, 0.02), (0, 0, 0.02), _rgb("#27a827")),
            Part(CYLINDER, (0.004, 0.005), (0, 0, 0.045), _rgb("#3d6b1f"), collide=False),
        ),
        0.036,
        0.05,
    )
    s["garlic"] = (
        (
            _round(0.017, "#f5f5f0"),
            Part(CAPSULE, (0.003, 0.006), (0, 0, 0.038), _rgb("#f5f5f0"), collide=False),
        ),
        0.034,
        0.044,
    )
    return s


ITEM_SHAPES = _item_shapes()


_COLLIDERS = {
    # flat-bottomed so that they stand still instead of rocking on a pole
    "grapes": Part(BOX, (0.018, 0.02, 0.013), (0, 0.003, 0.013)),
    "pear": Part(CYLINDER, (0.02, 0.026), (0, 0, 0.026)),
    "broccoli": Part(CYLINDER, (0.019, 0.021), (0, 0, 0.021)),
    "cabbage": Part(SPHERE, (0.022,), (0, 0, 0.022)),
}


# How many ways the fingers can hold an item's footprint over a half turn of the hand:
# 0 for a round one (any yaw holds it), 4 for a near-square one (either pair of faces);
# the rest (2) are held across their narrow axis, x, only.
ITEM_GRIP_FACES = {
    **dict.fromkeys(
        (
            "apple",
            "orange",
            "pear",
            "peach",
            "plum",
            "broccoli",
            "cabbage",
            "onion",
            "radish",
            "garlic",
        ),
        0,
    ),
    **dict.fromkeys(("grapes", "bell_pepper"), 4),
}


def item_entity(name: str, category: str, is_fruit: bool) -> Entity:
    parts, width, height = ITEM_SHAPES[category]
    return Entity(
        collider=_COLLIDERS.get(category),
        name=name,
        kind="item",
        parts=parts,
        attrs={
            "category": category,
            "group": "fruit" if is_fruit else "vegetable",
            "grip_faces": ITEM_GRIP_FACES.get(category, 2),
        },
        mass=0.04,
        grasp_width=width,
        height=height,
    )


# ---------------------------------------------------------------- receptacles
COLOURS = {
    "blue": "#1f4fd1",
    "red": "#d11f1f",
    "green": "#1fa83a",
    "yellow": "#e8c41f",
    "purple": "#8a2be2",
    "white": "#f2f2f2",
    "orange": "#f08a1f",
    "pink": "#f06ab0",
    "black": "#222222",
    "cyan": "#1fc8d1",
}


def basket_entity(name: str, colour: str, half: float = 0.065, wall: float = 0.04) -> Entity:
    c, t = _rgb(COLOURS[colour]), 0.004
    parts = (
        Part(BOX, (half, half, t), (0, 0, t), c),
        Part(BOX, (t, half, wall / 2), (half - t, 0, wall / 2), c),
        Part(BOX, (t, half, wall / 2), (-half + t, 0, wall / 2), c),
        Part(BOX, (half, t, wall / 2), (0, half - t, wall / 2), c),
        Part(BOX, (half, t, wall / 2), (0, -half + t, wall / 2), c),
    )
    return Entity(
        name=name,
        kind="receptacle",
        parts=parts,
        attrs={"colour": colour, "type": "basket", "half": half},
        movable=False,
        height=wall,
    )


def plate_entity(name: str, colour: str, radius: float = 0.085) -> Entity:
    c = _rgb(COLOURS[colour])
    rim = (*_rgb(COLOURS[colour])[:3], 1.0)
    parts = (
        Part(CYLINDER, (radius, 0.004), (0, 0, 0.004), c),
        Part(
            CYLINDER,
            (radius * 0.8, 0.0015),
            (0, 0, 0.0095),
            (*(0.85 * x for x in rim[:3]), 1.0),
        ),
    )
    return Entity(
        name=name,
        kind="receptacle",
        parts=parts,
        attrs={"colour": colour, "type": "plate", "half": radius * 0.8},
        movable=False,
        height=0.01,
    )


# ---------------------------------------------------------------- letter blocks
LETTER_CELL = 64  # texture pixels per cube face


def letter_texture(letter: str, colour: str, ink: str = "#141414") -> np.ndarray:
    """The top-face image of a letter block: ``letter`` centred on the block colour."""
    from PIL import Image, ImageDraw, ImageFont

    c = LETTER_CELL
    bg = tuple(int(255 * x) for x in _rgb(COLOURS[colour])[:3])
    fg = tuple(int(255 * x) for x in _rgb(ink)[:3])
    img = Image.new("RGB", (c, c), bg)
    draw = ImageDraw.Draw(img)
    font = ImageFont.load_default(size=int(c * 0.78))
    box = draw.textbbox((0, 0), letter, font=font)
    w, h = box[2] - box[0], box[3] - box[1]
    draw.text(((c - w) / 2 - box[0], (c - h) / 2 - box[1]), letter, fill=fg, font=font)
    # MuJoCo maps texture rows bottom-up; flip so the letter reads upright from above
    return np.ascontiguousarray(np.asarray(img)[::-1])


def letter_block_entity(name: str, letter: str, colour: str, half: float = 0.017) -> Entity:
    """A cube with ``letter`` printed on its top face (a thin textured label, drawn only)."""
    rgba = _rgb(COLOURS[colour])
    return Entity(
        name=name,
        kind="block",
        parts=(
            Part(BOX, (half, half, half), (0, 0, half), rgba),
            Part(
                BOX,
                (half * 0.92, half * 0.92, 0.0004),
                (0, 0, 2 * half + 0.0004),
                (1, 1, 1, 1),
                material="texture",
                collide=False,
            ),
        ),
        # a cube: held across either pair of faces (`--expert-square-grip`); no slot asks
        # for a yaw, so the letter ends as turned as it lay whichever pair is taken
        attrs={"letter": letter, "colour": colour, "grip_faces": 4},
        mass=0.03,
        grasp_width=2 * half,
        height=2 * half,
        texture=letter_texture(letter, colour),
    )


def slot_entity(name: str, index: int, half: float = 0.028, colour: str = "white") -> Entity:
    """A flat square pad on the table marking position ``index`` of the word."""
    c = _rgb(COLOURS[colour])
    t = 0.0015
    edge = 0.003
    parts = (
        Part(BOX, (half, half, t), (0, 0, t), (*(0.55 * x for x in c[:3]), 1.0)),
        Part(BOX, (half, edge, t), (0, half - edge, 2 * t), c, collide=False),
        Part(BOX, (half, edge, t), (0, -half + edge, 2 * t), c, collide=False),
        Part(BOX, (edge, half, t), (half - edge, 0, 2 * t), c, collide=False),
        Part(BOX, (edge, half, t), (-half + edge, 0, 2 * t), c, collide=False),
    )
    return Entity(
        name=name,
        kind="slot",
        parts=parts,
        attrs={"index": index, "half": half},
        movable=False,
        height=2 * t,
    )


# ------------------------------------------------------------ peg insertion
PEG_SHAPES = ("circular", "rectangular", "l_shaped")
HOLE_CELL = 0.005  # grid of the holed block's top layer
PEG_CLEARANCE = 0.0012  # per side: tight enough that insertion needs care


def _hole_cells(shape: str, n: int) -> np.ndarray:
    """bool (n, n) grid [iy, ix], True where the top layer is cut away."""
    c = (np.arange(n) - (n - 1) / 2) * HOLE_CELL
    x, y = np.meshgrid(c, c)
    if shape == "circular":
        return x**2 + y**2 < 0.0105**2
    if shape == "rectangular":
        return (np.abs(x) < 0.008) & (np.abs(y) < 0.013)
    if shape == "l_shaped":
        return ((np.abs(x) < 0.008) & (np.abs(y) < 0.013)) | (
            (x > 0) & (x < 0.018) & (y > -0.013) & (y < -0.002)
        )
    raise ValueError(f"unknown peg shape {shape!r}; choose one of {PEG_SHAPES}")


def holed_block_entity(name: str, colour: str, shape: str, half: float = 0.0225) -> Entity:
    """A base block with a ``shape`` hole (2 cm deep) and a white mark on its +y edge."""
    n = round(2 * half / HOLE_CELL)
    hole = _hole_cells(shape, n)
    floor, top = 0.01, 0.03
    rgba = _rgb(COLOURS[colour])
    parts = [Part(BOX, (half, half, floor / 2), (0, 0, floor / 2), rgba)]
    for iy in range(n):
        ix = 0
        while ix < n:  # one box per run of solid cells in a row
            if hole[iy, ix]:
                ix += 1
                continue
            start = ix
            while ix < n and not hole[iy, ix]:
                ix += 1
            x0, x1 = -half + start * HOLE_CELL, -half + ix * HOLE_CELL
            yc = -half + (iy + 0.5) * HOLE_CELL
            size = ((x1 - x0) / 2, HOLE_CELL / 2, (top - floor) / 2)
            parts.append(Part(BOX, size, ((x0 + x1) / 2, yc, (floor + top) / 2), rgba))
    parts.append(
        Part(
            BOX,
            (half * 0.5, 0.002, 0.0005),
            (0, half - 0.003, top + 0.0005),
            (1, 1, 1, 1),
            collide=False,
        )
    )
    return Entity(
        name=name,
        kind="base",
        parts=tuple(parts),
        # grip_faces 4: the fingers hold its square footprint across either pair of faces
        attrs={"colour": colour, "shape": shape, "half": 0.004, "grasp_z": 0.040, "grip_faces": 4},
        mass=0.05,
        grasp_width=2 * half,
        height=top,
    )


def peg_entity(name: str, shape: str, colour: str = "white", height: float = 0.06) -> Entity:
    """A peg whose cross-section fits the ``shape`` hole with PEG_CLEARANCE per side."""
    k = PEG_CLEARANCE
    rgba = _rgb(COLOURS[colour])
    h = height / 2
    if shape == "circular":
        parts = (Part(CYLINDER, (0.0105 - 0.0025 - k, h), (0, 0, h), rgba),)
    elif shape == "rectangular":
        parts = (Part(BOX, (0.0075 - k, 0.0125 - k, h), (0, 0, h), rgba),)
    elif shape == "l_shaped":
        parts = (
            Part(BOX, (0.0075 - k, 0.0125 - k, h), (0, 0, h), rgba),
            Part(BOX, (0.00625 - k / 2, 0.005 - k, h), (0.01125 - k / 2, -0.0075, h), rgba),
        )
    else:
        raise ValueError(f"unknown peg shape {shape!r}; choose one of {PEG_SHAPES}")
    return Entity(
        name=name,
        kind="peg",
        parts=parts,
        attrs={"shape": shape, "colour": colour, "grasp_z": 0.052},
        mass=0.02,
        height=height,
    )


def fixture_entity(
    name: str = "fixture", inner_half: float = 0.0305, wall: float = 0.015
) -> Entity:
    """A square pocket the base block is seated in; a white mark on its +y wall."""
    c = _rgb(COLOURS["black"])
    t = 0.005
    o = inner_half + t
    parts = (
        Part(BOX, (o, o, 0.0015), (0, 0, 0.0015), c),
        Part(BOX, (t, o, wall / 2), (inner_half + t, 0, wall / 2), c),
        Part(BOX, (t, o, wall / 2), (-inner_half - t, 0, wall / 2), c),
        Part(BOX, (o, t, wall / 2), (0, inner_half + t, wall / 2), c),
        Part(BOX, (o, t, wall / 2), (0, -inner_half - t, wall / 2), c),
        Part(
            BOX,
            (0.012, t * 0.8, 0.0005),
            (0, inner_half + t, wall + 0.0005),
            (1, 1, 1, 1),
            collide=False,
        ),
    )
    return Entity(
        name=name,
        kind="fixture",
        parts=parts,
        attrs={"half": inner_half},
        movable=False,
        height=0.003,  # the pocket floor: what a seated block rests on
    )
