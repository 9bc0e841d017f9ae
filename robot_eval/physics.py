"""A physics replay of one pick-and-place episode in MuJoCo: the grasp can miss, slip or knock.

The scene's objects become rigid bodies on a static table (their world 3D boxes: spheres for the
round categories, upright cylinders for the round-footprint ones, boxes for the rest; mass from
volume x density; friction of plastic / cardboard on a gripper pad). A parallel-jaw gripper hangs
from a mocap body through a weld: the planner moves the mocap, the fingers are position actuators
on slide joints. The sequence is the official robot code's: above the pick point, descend to the
pick point's height minus a fixed offset, close, lift 10 cm, move above the place point, lower,
open, retreat. Fixed time step, no randomness: one episode is deterministic on one thread.

Success is read from the simulation, as the paper's judges saw it: the pick holds when the target
(not another object) is lifted >= 5 cm and still in the fingers after the lift; the place holds
when, after release, the target rests upright on the table and passes the place rule
(`vgpi.place.judge_place`), and no other object left the table.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vgpi.errors import VgpiError

ROUND = {"sphere"}  # categories' shapes simulated as spheres
UPRIGHT_ROUND = {"cup", "cylinder", "bottle", "bowl", "flowers", "cap"}  # as cylinders
DENSITY = 350.0  # kg / m^3: hollow plastic and cardboard objects (a 7 x 7 x 10 cm box: 0.17 kg)
OBJECT_FRICTION = 0.8  # sliding friction of plastic / cardboard on rubber pads
TABLE_FRICTION = 0.5
FINGER_FRICTION = 1.2
MAX_OPENING = 0.20  # m between the fingers' centres when open (ENV2's bowls are 18 cm wide)
# The official robot code (LGRM/util.py, vg_targets): pick = the mean of the box's points after
# floor removal + 3 cm along the robot's forward axis + 1 cm sideways, at height max(mean z, 2 cm);
# the place point at the pick's height. The forward offset makes up for the camera seeing only
# the near half of an object; vgpi's place point is a footprint centre already, so it gets none.
PICK_OFFSET_FORWARD = 0.03
PICK_OFFSET_SIDE = 0.0  # the official 1 cm is along an axis of their robot we cannot place here
MIN_GRASP_Z = 0.027  # the official 2 cm, raised so that vgpi's 5 cm pads clear the table
LIFT = 0.10  # m
HOLD_LIFT = 0.05  # m the target must rise to count as picked
TIMESTEP = 0.002  # s


@dataclass(frozen=True)
class PhysicsConfig:
    forward_offset: float = PICK_OFFSET_FORWARD
    side_offset: float = PICK_OFFSET_SIDE
    lift: float = LIFT
    finger_force: float = 30.0  # N each finger pushes with (parallel grippers: 20-235 N)
    friction: float = FINGER_FRICTION
    density: float = DENSITY


@dataclass
class PhysicsOutcome:
    picked: bool
    placed: bool
    reason: str  # "" on success; missed / grasped the wrong object / slipped / collided / fell ...
    lifted_ids: list[int] = field(default_factory=list)
    final_centres: dict[int, list[float]] = field(default_factory=dict)
    start_centres: dict[int, list[float]] = field(default_factory=dict)
    held_after_lift: bool = False
    trace: list[dict] = field(default_factory=list)  # the target after each planner move
    bodies: list[dict] = field(
        default_factory=list
    )  # id, geom, size, start / final pose (xyz + wxyz)


def mujoco_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("mujoco") is not None


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise VgpiError(
            "the mujoco replay needs the package mujoco: pip install 'vgpi[physics]' "
            "(or --engine geometric)"
        ) from None
    return mujoco


def object_geom(shape: str, extent: np.ndarray) -> tuple[str, str]:
    """The MuJoCo geom type and size of an object with world extent `extent` (x, y, z)."""
    ex, ey, ez = (max(float(v), 0.005) for v in extent)
    if shape in ROUND:
        return "sphere", f"{min(ex, ey, ez) / 2:.5f}"
    if shape in UPRIGHT_ROUND:
        return "cylinder", f"{min(ex, ey) / 2:.5f} {ez / 2:.5f}"
    return "box", f"{ex / 2:.5f} {ey / 2:.5f} {ez / 2:.5f}"


def geom_volume(kind: str, size: str) -> float:
    s = [float(v) for v in size.split()]
    if kind == "sphere":
        return 4 / 3 * np.pi * s[0] ** 3
    if kind == "cylinder":
        return np.pi * s[0] ** 2 * 2 * s[1]
    return 8 * s[0] * s[1] * s[2]


def separate(centres: np.ndarray, extents: np.ndarray, shapes: list[str]) -> np.ndarray:
    """World extents shrunk (at most to 60%; spheres, whose boxes are exact, not at all) so that no
    two objects' boxes overlap on the table: a rotated object's axis-aligned box is larger than
    the object and would start the simulation inside its neighbour."""
    ext = np.asarray(extents, np.float64).copy()
    floor = ext * np.array([[1.0 if s in ROUND else 0.6] for s in shapes])
    c = np.asarray(centres, np.float64)
    for _ in range(8):
        moved = False
        for i in range(len(c)):
            for j in range(i + 1, len(c)):
                over = (ext[i, :2] + ext[j, :2]) / 2 - np.abs(c[i, :2] - c[j, :2]) + 0.002
                if (over > 0).all():
                    a = int(np.argmin(over))
                    ext[[i, j], a] = np.maximum(ext[[i, j], a] - over[a], floor[[i, j], a])
                    moved = True
        if not moved:
            break
    return ext


def scene_xml(
    ids: list[int],
    shapes: list[str],
    centres: np.ndarray,
    extents: np.ndarray,
    table: tuple[float, float, float, float],
    start: np.ndarray,
    config: PhysicsConfig,
) -> str:
    """MJCF of the table (x0, x1, y0, y1; top at z = 0), the objects and the gripper at `start`."""
    x0, x1, y0, y1 = table
    bodies = []
    for k, shape, c, e in zip(ids, shapes, centres, separate(centres, extents, shapes)):
        kind, size = object_geom(shape, e)
        mass = max(config.density * geom_volume(kind, size), 0.02)
        z = float(e[2]) / 2 + 0.0005 if kind != "sphere" else float(size) + 0.0005
        rolling = ' condim="6"'  # torsional and rolling friction: held objects do not spin out
        bodies.append(
            f'<body name="obj{k}" pos="{c[0]:.5f} {c[1]:.5f} {z:.5f}"><freejoint/>'
            f'<geom type="{kind}" size="{size}" mass="{mass:.4f}" '
            f'friction="{OBJECT_FRICTION} 0.01 0.002"{rolling}/></body>'
        )
    half = MAX_OPENING / 2
    sx, sy, sz = (float(v) for v in start)
    kp = config.finger_force / 0.02  # the force at 2 cm short of the closed target
    return f"""<mujoco>
  <option timestep="{TIMESTEP}" gravity="0 0 -9.81" cone="elliptic" impratio="10"
          integrator="implicitfast"/>
  <default><geom solref="0.004 1" solimp="0.95 0.99 0.001"/></default>
  <worldbody>
    <geom name="table" type="box" size="{(x1 - x0) / 2:.4f} {(y1 - y0) / 2:.4f} 0.02"
          pos="{(x0 + x1) / 2:.4f} {(y0 + y1) / 2:.4f} -0.02"
          friction="{TABLE_FRICTION} 0.005 0.0001"/>
    {"".join(bodies)}
    <body name="hand" mocap="true" pos="{sx:.5f} {sy:.5f} {sz:.5f}"/>
    <body name="palm" pos="{sx:.5f} {sy:.5f} {sz:.5f}">
      <freejoint/>
      <geom type="box" size="{half + 0.01:.4f} 0.03 0.01" mass="0.6" pos="0 0 0.06"/>
      <body name="left" pos="{-half:.4f} 0 0">
        <joint name="left" type="slide" axis="1 0 0" range="0 {half:.4f}" damping="20"/>
        <geom type="box" size="0.006 0.025 0.025" mass="0.05"
              friction="{config.friction} 0.05 0.001" condim="6"/>
      </body>
      <body name="right" pos="{half:.4f} 0 0">
        <joint name="right" type="slide" axis="-1 0 0" range="0 {half:.4f}" damping="20"/>
        <geom type="box" size="0.006 0.025 0.025" mass="0.05"
              friction="{config.friction} 0.05 0.001" condim="6"/>
      </body>
    </body>
  </worldbody>
  <equality><weld body1="hand" body2="palm" solref="0.01 1"/></equality>
  <contact><exclude body1="left" body2="right"/></contact>
  <actuator>
    <position joint="left" kp="{kp:.1f}" ctrlrange="0 {half:.4f}" forcerange="-{config.finger_force} {config.finger_force}"/>
    <position joint="right" kp="{kp:.1f}" ctrlrange="0 {half:.4f}" forcerange="-{config.finger_force} {config.finger_force}"/>
  </actuator>
</mujoco>"""


class _Sim:
    """The model, its data and the planner's moves (the palm frame: fingertips at z = 0)."""

    def __init__(self, xml: str, ids: list[int], target: int | None = None) -> None:
        self.target = target
        self.trace: list[dict] = []
        mj = _mujoco()
        self.mj = mj
        self.model = mj.MjModel.from_xml_string(xml)
        self.data = mj.MjData(self.model)
        self.ids = ids
        self.body = {k: mj.mj_name2id(self.model, mj.mjtObj.mjOBJ_BODY, f"obj{k}") for k in ids}
        self.hand = self.model.body("hand").mocapid[0]
        self.fingers = [
            mj.mj_name2id(self.model, mj.mjtObj.mjOBJ_BODY, n) for n in ("left", "right")
        ]
        self.finger_geoms = {
            g for g in range(self.model.ngeom) if self.model.geom_bodyid[g] in self.fingers
        }
        self.qfinger = [self.model.jnt_qposadr[self.model.joint(n).id] for n in ("left", "right")]
        mj.mj_forward(self.model, self.data)

    def pose(self, k: int) -> list[float]:
        b = self.body[k]
        return np.r_[self.data.xpos[b], self.data.xquat[b]].round(5).tolist()

    def geom(self, k: int) -> tuple[str, list[float]]:
        g = int(self.model.body_geomadr[self.body[k]])
        kind = {2: "sphere", 5: "cylinder", 6: "box"}[int(self.model.geom_type[g])]
        return kind, self.model.geom_size[g].round(5).tolist()

    def centre(self, k: int) -> np.ndarray:
        return self.data.xpos[self.body[k]].copy()

    def run(self, seconds: float, to: np.ndarray | None = None, close: float | None = None) -> None:
        """Move the mocap in a straight line to `to` (and set the fingers) over `seconds`."""
        if close is not None:
            self.data.ctrl[:] = close
        steps = max(round(seconds / TIMESTEP), 1)
        start = self.data.mocap_pos[self.hand].copy()
        for n in range(1, steps + 1):
            if to is not None:  # a minimum-jerk path, at rest at both ends, done at 80% of the time
                tau = min(1.0, n / (0.8 * steps))
                ease = tau**3 * (10 - 15 * tau + 6 * tau**2)
                self.data.mocap_pos[self.hand] = start + (np.asarray(to) - start) * ease
            self.mj.mj_step(self.model, self.data)
        if self.target is not None:
            self.trace.append(
                {
                    "t": round(float(self.data.time), 3),
                    "target": self.centre(self.target).round(4).tolist(),
                    "fingers": self.touching_fingers(self.target),
                    "upright": self.upright(self.target),
                    "opening": round(float(MAX_OPENING - self.data.qpos[self.qfinger].sum()), 4),
                }
            )

    def touching_fingers(self, k: int) -> int:
        """How many fingers touch object k."""
        body = self.body[k]
        touched = set()
        for c in self.data.contact[: self.data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            b1, b2 = self.model.geom_bodyid[g1], self.model.geom_bodyid[g2]
            if b1 == body and g2 in self.finger_geoms:
                touched.add(b2)
            elif b2 == body and g1 in self.finger_geoms:
                touched.add(b1)
        return len(touched)

    def upright(self, k: int) -> bool:
        """The body's z axis within 30 degrees of the world's."""
        return bool(self.data.xmat[self.body[k]].reshape(3, 3)[2, 2] > np.cos(np.radians(30)))


def simulate_episode(
    ids: list[int],
    shapes: list[str],
    centres: np.ndarray,
    extents: np.ndarray,
    table: tuple[float, float, float, float],
    target: int,
    pick: np.ndarray | None,
    place: np.ndarray | None,
    judge=None,
    config: PhysicsConfig = PhysicsConfig(),
) -> PhysicsOutcome:
    """Run the episode's pick at `pick` and place at `place` (world points; None: that part
    fails with its reason). `judge(point) -> (ok, reason)` is the place rule on the target's
    final table position."""
    if pick is None or not np.isfinite(pick).all():
        return PhysicsOutcome(False, False, "missed: no pick point")
    x0, x1, y0, y1 = table
    if not (x0 <= pick[0] <= x1 and y0 <= pick[1] <= y1):
        return PhysicsOutcome(False, False, "missed: the pick point is outside the table")
    pick = np.array(
        [pick[0] + config.side_offset, pick[1] + config.forward_offset, max(pick[2], MIN_GRASP_Z)]
    )
    grasp_z = float(pick[2])
    if grasp_z > 0.5:
        return PhysicsOutcome(False, False, "unreachable: the pick point is 0.5 m above the table")
    high = 0.30
    xml = scene_xml(
        ids, shapes, centres, extents, table, np.array([pick[0], pick[1], high]), config
    )
    sim = _Sim(xml, ids, target)
    sim.run(0.3)  # let the objects settle on the table
    start = {k: sim.centre(k) for k in ids}
    start_pose = {k: sim.pose(k) for k in ids}
    open_, shut = 0.0, MAX_OPENING / 2
    sim.run(0.8, np.array([pick[0], pick[1], grasp_z]), open_)
    sim.run(0.5, close=shut)
    sim.run(0.8, np.array([pick[0], pick[1], grasp_z + config.lift]))
    sim.run(0.3)
    rise = {k: float(sim.centre(k)[2] - start[k][2]) for k in ids}
    lifted = [k for k in ids if rise[k] >= HOLD_LIFT]
    held = target in lifted and sim.touching_fingers(target) >= 1
    outcome = PhysicsOutcome(
        held, False, "", lifted, {}, {k: start[k].round(4).tolist() for k in ids}, held
    )

    def finish(reason: str) -> PhysicsOutcome:
        outcome.reason = reason
        outcome.final_centres = {k: sim.centre(k).round(4).tolist() for k in ids}
        outcome.bodies = [
            {"id": k, "geom": g, "size": sz, "start": start_pose[k], "final": sim.pose(k)}
            for k in ids
            for g, sz in [sim.geom(k)]
        ]
        outcome.trace = sim.trace
        return outcome

    if not held:
        if target in lifted:
            return finish("slipped: lifted, then lost from the fingers")
        others = [k for k in lifted if k != target]
        if others:
            return finish("grasped the wrong object")
        if rise[target] > 0.01:
            return finish("slipped: the target rose less than 5 cm")
        return finish("missed: the fingers closed beside the target")
    if place is None or not np.isfinite(place).all():
        return finish("no place point")
    # as the official arm does: up to the travel height, across, and down at the place point
    sim.run(0.8, np.array([pick[0], pick[1], high]))
    sim.run(1.5, np.array([place[0], place[1], high]))
    if sim.touching_fingers(target) == 0:
        return finish("slipped: dropped while carrying")
    sim.run(1.2, np.array([place[0], place[1], grasp_z + 0.005]))
    sim.run(0.4, close=open_)
    sim.run(0.5, np.array([place[0], place[1], high]))
    sim.run(0.5)
    final = {k: sim.centre(k) for k in ids}
    off_table = [
        k
        for k in ids
        if final[k][2] < -0.01 or not (x0 <= final[k][0] <= x1 and y0 <= final[k][1] <= y1)
    ]
    if target in off_table:
        return finish("fell: the target left the table")
    if any(k != target for k in off_table):
        return finish("collided: another object was knocked off the table")
    speed = float(np.linalg.norm(sim.data.cvel[sim.body[target]][3:]))
    if speed > 0.05 or (not sim.upright(target) and shapes[ids.index(target)] not in ROUND):
        return finish("fell: the target did not come to rest upright")
    if judge is not None:
        ok, why = judge(final[target])
        if not ok:
            return finish(f"placed, but {why}")
    outcome.placed = True
    return finish("")
