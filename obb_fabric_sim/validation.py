"""Textbook checks of the twin's cloth physics (`obb-fabric bench sim`, test_sim_textbook.py).

Each check builds a `ClothSheet` (or a `SimCell`) with nominal factors, measures one number
and returns it beside the textbook's:

- hanging-chain swing in vacuum: f1 = 1.2025 / (2 pi) sqrt(g / L) (the first zero of J0,
  2.405, over 2), L the free hang below the clamp's lip;
- the same swing in still air: the added mass of the air m_a (plate theory, rho pi b / 4 per
  unit area for a strip of width b) adds inertia and no weight, so f = f1 sqrt(mu / (mu + m_a));
- steady tilt of the hanging sheet in a 0.8 m/s flow against its face: a hinged flat plate
  with the normal force 0.5 rho C_n (U cos phi)^2 balances its weight's moment when
  sin phi / cos^2 phi = rho C_n U^2 / (2 mu g);
- Peirce's cantilever (ASTM D1388): a strip clamped horizontally with the overhang l = 2c,
  c = (G / w)^(1/3) its bending length (G rigidity per width, w = mu g weight per area),
  droops so that the chord to its tip makes 41.5 deg with the horizontal
  (c = l (cos(phi / 2) / (8 tan phi))^(1/3));
- energy of the swing with air and damping off: conserved; the twin's loss per period is
  the solver's own;
- convergence: Table III case 1's true d_min and OBB clearance (nominal factors, the paper's
  p_c) with the mesh doubled and with the substep halved (the same hang) move by at most 1 mm.

Positions in metres, base_link, z up; frequencies in Hz; angles in degrees.
"""

from dataclasses import dataclass, replace

import numpy as np

from obb_fabric.cell_geometry import PAPER_CASES
from obb_fabric.obb import obb_from_points
from obb_fabric_sim.cell import SimCell, run_trial
from obb_fabric_sim.cloth import GRAVITY, AeroParams, ClothSheet, physics_by_name
from obb_fabric_sim.collect import make_trajectory
from obb_fabric_sim.fabrics import FabricSpec, fabric_by_name

G = -GRAVITY[2]
#: First zero of J0 over 2: the hanging chain's f1 = CHAIN_ROOT / (2 pi) sqrt(g / L).
CHAIN_ROOT = 2.404826 / 2
#: Peirce's droop angle at an overhang of twice the bending length (ASTM D1388) [deg].
PEIRCE_ANGLE = 41.5
#: The flat plate's normal-force coefficient of the steady-tilt check (the twin's 'v2' C_n).
PLATE_CN = 1.17
#: Speed of the steady-tilt check: the paper's v_c^x [m/s].
TILT_SPEED = 0.8
VACUUM = AeroParams(air_density=0.0)
#: Damping [1/s] that settles the static checks (cantilever, sag) quickly.
SETTLE_DAMPING = 20.0


@dataclass(frozen=True)
class Check:
    """One textbook comparison: the twin's value against the textbook's, and the tolerance."""

    name: str
    fabric: str
    unit: str
    twin: float
    textbook: float
    #: Allowed |ratio - 1| (or, with absolute=True, allowed |twin - textbook| in `unit`).
    tolerance: float
    absolute: bool = False

    @property
    def ratio(self) -> float:
        """Twin over textbook."""
        return self.twin / self.textbook if self.textbook else float('nan')

    @property
    def ok(self) -> bool:
        """Whether the twin is within the tolerance."""
        if self.absolute:
            return abs(self.twin - self.textbook) <= self.tolerance
        return abs(self.ratio - 1.0) <= self.tolerance


def free_hang(sheet: ClothSheet) -> float:
    """Rest length of the free sheet below the clamp's lip [m]."""
    return (sheet.ny - 2) * sheet.hy


def added_mass_per_area(spec: FabricSpec, physics=None,
                        air_density=AeroParams.air_density) -> float:
    """Plate theory's added mass of the air per unit area [kg/m^2] as the model applies it."""
    return physics_by_name(physics).added_mass * air_density * np.pi * spec.width / 4.0


def _sheet(fabric, physics, aero=None, **kwargs) -> ClothSheet:
    spec = fabric if isinstance(fabric, FabricSpec) else fabric_by_name(fabric)
    return ClothSheet(spec, np.zeros(3), physics=physics, aero=aero, **kwargs)


def _crossing_frequency(times, signal) -> float:
    """Frequency [Hz] from the zero crossings of a signal about its mean (linear interpolation)."""
    s = signal - signal.mean()
    idx = np.nonzero(np.signbit(s[:-1]) != np.signbit(s[1:]))[0]
    if len(idx) < 3:
        raise RuntimeError('fewer than three zero crossings: run the swing longer')
    t = times[idx] - s[idx] * (times[idx + 1] - times[idx]) / (s[idx + 1] - s[idx])
    return (len(t) - 1) / (2.0 * (t[-1] - t[0]))


def swing(fabric='A', physics=None, air=True, duration=None, speed=0.02, dt=None, ny=None,
          nx=None, damping=None):
    """Swing the hanging sheet from rest with a small kick; return (times, centre-of-mass x).

    The kick is a horizontal velocity growing linearly from 0 at the lip to `speed` [m/s] at
    the lower edge (mostly the first mode); the clamp stays still, the air (when on) too.
    damping: replaces the model's global damping [1/s] when given.
    """
    sheet = _sheet(fabric, physics, None if air else VACUUM, dt=dt, ny=ny, nx=nx)
    if damping is not None:
        sheet.damping = damping
    clamp = sheet.clamp_positions(np.zeros(3))
    depth = -sheet.rest[..., 2:, :, 2:3] / free_hang(sheet)
    sheet.v[..., 2:, :, :] = speed * depth * np.array([1.0, 0.0, 0.0])
    if duration is None:
        duration = 3.0 if not air else 6.0
    steps = int(round(duration / sheet.dt))
    every = max(1, int(round(2e-3 / sheet.dt)))
    still = np.zeros(3)
    times, com = [], []
    mass = sheet.mass[2:, :, None]
    for k in range(1, steps + 1):
        sheet.substep(clamp, still)
        if k % every == 0:
            times.append(k * sheet.dt)
            com.append(float((mass * sheet.x[2:]).sum(axis=(0, 1))[0] / mass.sum()))
    return np.array(times), np.array(com)


def swing_frequency(fabric='A', physics=None, air=True, **kwargs) -> float:
    """Measure the twin's first swing frequency [Hz] of the hanging sheet (air on or off)."""
    return _crossing_frequency(*swing(fabric, physics, air, **kwargs))


def textbook_swing_frequency(fabric='A', physics=None, air=True) -> float:
    """f1 of the hanging chain of the sheet's free hang [Hz], with the air's added mass."""
    sheet = _sheet(fabric, physics)
    f1 = CHAIN_ROOT / (2 * np.pi) * np.sqrt(G / free_hang(sheet))
    if not air:
        return f1
    mu = sheet.spec.area_density
    return f1 * np.sqrt(mu / (mu + added_mass_per_area(sheet.spec, physics)))


def steady_tilt(fabric='A', physics=None, speed=TILT_SPEED, duration=4.0) -> float:
    """Measure the twin's steady tilt [deg] in a uniform flow against the face (OBB theta - 90 deg).

    The clamp is still, the air blows at `speed` along +x (Galilean-equivalent to a clamp
    moving at -speed in still air once no damping acts in the fixed frame); C_n = PLATE_CN.
    The tilt is averaged over the last second.
    """
    sheet = _sheet(fabric, physics, AeroParams(normal=PLATE_CN))
    clamp = sheet.clamp_positions(np.zeros(3))
    air = np.array([speed, 0.0, 0.0])
    steps = int(round(duration / sheet.dt))
    every = max(1, int(round(1e-2 / sheet.dt)))
    tilts = []
    for k in range(1, steps + 1):
        sheet.substep(clamp, air)
        if k % every == 0 and k * sheet.dt > duration - 1.0:
            tilts.append(abs(np.degrees(obb_from_points(sheet.x[1:].reshape(-1, 3))[6]) - 90))
    return float(np.mean(tilts))


def textbook_tilt(fabric='A', speed=TILT_SPEED) -> float:
    """Return the hinged flat plate's steady tilt [deg].

    sin phi / cos^2 phi = rho C_n U^2 / (2 mu g).
    """
    k = AeroParams.air_density * PLATE_CN * speed**2 / (2 * fabric_by_name(fabric).area_density * G)
    s = (-1.0 + np.sqrt(1.0 + 4.0 * k * k)) / (2.0 * k)
    return float(np.degrees(np.arcsin(s)))


def bending_length(spec: FabricSpec) -> float:
    """Peirce's bending length c = (G / (mu g))^(1/3) [m]."""
    return (spec.bending_rigidity / (spec.area_density * G)) ** (1.0 / 3.0)


def cantilever_droop(fabric='A', physics=None, cells=16, duration=3.0, nx=None) -> float:
    """Measure the twin's droop [deg] of a strip clamped horizontally with overhang 2c (ASTM D1388).

    The strip has the fabric's width (nx columns) and `cells` rows along the overhang; clamped
    at rest pointing along +x, it settles in still air. The angle is the chord from the
    clamp's lip to the middle of the tip below the horizontal.
    """
    spec = fabric_by_name(fabric)
    model = physics_by_name(physics)
    overhang = 2.0 * bending_length(spec)
    h = overhang / cells
    # 'v1' clamps one row spacing (h), 'v2' its band in metres.
    strip = replace(spec, height=overhang + (h if model.clamp_band is None else model.clamp_band))
    sheet = ClothSheet(strip, np.zeros(3), physics=model, ny=cells + 2, nx=nx,
                       hang_axis=(1.0, 0.0, 0.0))
    # A damping in the fixed frame settles it faster; it does not move the equilibrium.
    sheet.damping = SETTLE_DAMPING
    clamp = sheet.clamp_positions(np.zeros(3))
    still = np.zeros(3)
    for _ in range(int(round(duration / sheet.dt))):
        sheet.substep(clamp, still)
    tip = sheet.x[-1].mean(axis=0) - sheet.x[1].mean(axis=0)
    return float(np.degrees(np.arctan2(-tip[2], tip[0])))


def energy_loss_per_period(fabric='A', physics=None, periods=4, speed=0.02, dt=None) -> float:
    """Relative loss of the swing's energy per period with air and damping off.

    From the decay of the centre of mass's swing amplitude A (energy ~ A^2): a line fitted
    to log |A| at the extremes over `periods` periods of the textbook f1.
    """
    period = 1.0 / textbook_swing_frequency(fabric, physics, air=False)
    times, com = swing(fabric, physics, air=False, duration=periods * period + 0.2 * period,
                       speed=speed, dt=dt, damping=0.0)
    s = com - com.mean()
    extremes = np.nonzero((np.abs(s[1:-1]) >= np.abs(s[:-2]))
                          & (np.abs(s[1:-1]) > np.abs(s[2:]))
                          & (np.abs(s[1:-1]) > 0.5 * np.abs(s).max()))[0] + 1
    rate = np.polyfit(times[extremes], np.log(np.abs(s[extremes])), 1)[0]
    return float(1.0 - np.exp(2.0 * rate * period))


def rest_sag(fabric='A', physics=None, duration=1.0, ny=None, dt=None) -> float:
    """Stretch of the free hang at rest beyond the fabric's elastic one (relative).

    The elastic stretch of a hanging strip under its weight is mu g L^2 / (2 k), k the
    tensile stiffness per width; the rest is the solver's (unconverged constraints).
    """
    sheet = _sheet(fabric, physics, ny=ny, dt=dt)
    clamp = sheet.clamp_positions(np.zeros(3))
    still = np.zeros(3)
    for _ in range(int(round(duration / sheet.dt))):
        sheet.substep(clamp, still)
    length = free_hang(sheet)
    column = sheet.x[1:, sheet.nx // 2]
    hang = np.sum(np.linalg.norm(np.diff(column, axis=0), axis=-1))
    spec = sheet.spec
    elastic = spec.area_density * G * length / (2 * spec.stretch_stiffness)
    return float(hang / length - 1.0 - elastic)


def case1_clearances(fabric='A', physics=None, nx=None, ny=None, dt=None) -> tuple:
    """Table III case 1 with the paper's p_c, nominal factors: (true d_min, OBB d_min) [m].

    No settling at the goal after the stop (run_trial's `settle`): the fabric hangs there
    over 300 mm beyond case 1's box, so both figures are the full trial's to the bit (checked
    at the default and the doubled mesh), at a fifth less cost.
    """
    case = PAPER_CASES[0]
    trajectory = make_trajectory(case.paper_control)
    cell = SimCell(fabric, case, 0, variation=0.0, camera=None, nx=nx, ny=ny, dt=dt,
                   endpoint=trajectory.start, physics=physics)
    result = run_trial(trajectory, seed=0, cell=cell, render=False, settle=0.0)
    return result.min_distance, result.obb_min_distance


def refined_grid(physics=None) -> tuple:
    """Return the model's grid with every cell halved: (nx, ny) (rows 0-1 stay the clamp)."""
    model = physics_by_name(physics)
    if model.clamp_band is None:
        return 2 * model.nx - 1, 2 * model.ny - 1
    return 2 * model.nx - 1, 2 * (model.ny - 2) + 2


def convergence(fabric='A', physics=None) -> dict:
    """Case 1's clearances at the default grid and substep, the mesh doubled, dt halved [m]."""
    model = physics_by_name(physics)
    nx, ny = refined_grid(model)
    return {'default': case1_clearances(fabric, model),
            'mesh x2': case1_clearances(fabric, model, nx=nx, ny=ny),
            'dt / 2': case1_clearances(fabric, model, dt=model.dt / 2)}


def checks(physics=None, fabrics=('A', 'B', 'C', 'D'), convergence_fabrics=('A', 'B')):
    """Every textbook check of the module docstring for one cloth model: yields Checks."""
    for fabric in fabrics:
        yield Check('hanging-chain swing, air off', fabric, 'Hz',
                    swing_frequency(fabric, physics, air=False),
                    textbook_swing_frequency(fabric, physics, air=False), 0.02)
    for fabric in fabrics:
        yield Check('the same swing in air (added mass)', fabric, 'Hz',
                    swing_frequency(fabric, physics, air=True, duration=8.0),
                    textbook_swing_frequency(fabric, physics, air=True), 0.10)
    for fabric in fabrics[:2]:
        yield Check(f'steady tilt at {TILT_SPEED} m/s (flat plate, C_n {PLATE_CN})', fabric,
                    'deg', steady_tilt(fabric, physics), textbook_tilt(fabric), 0.05)
    for cells in (4, 8):
        yield Check(f'Peirce cantilever at 2c, {cells} cells', 'A', 'deg',
                    cantilever_droop('A', physics, cells), PEIRCE_ANGLE,
                    0.10 if cells == 4 else 0.03)
    for fabric in fabrics[:2]:
        yield Check('sag at rest beyond the elastic stretch', fabric, '%',
                    100 * rest_sag(fabric, physics), 0.0, 0.1, absolute=True)
    for fabric in fabrics[:2]:
        yield Check('energy lost per period, air and damping off', fabric, '%',
                    100 * energy_loss_per_period(fabric, physics), 0.0, 1.0, absolute=True)
    for fabric in convergence_fabrics:
        runs = convergence(fabric, physics)
        base_true, base_obb = runs.pop('default')
        for variant, (d_true, d_obb) in runs.items():
            yield Check(f'case 1 true d_min, {variant}', fabric, 'mm', 1e3 * d_true,
                        1e3 * base_true, 1.0, absolute=True)
            yield Check(f'case 1 OBB clearance, {variant}', fabric, 'mm', 1e3 * d_obb,
                        1e3 * base_obb, 1.0, absolute=True)


def table(physics=None, **kwargs):
    """Yield the checks as markdown rows (twin, textbook, ratio or difference, verdict)."""
    yield '| check | fabric | twin | textbook | ratio (or difference) | tolerance | ok |'
    yield '|---|---|---|---|---|---|---|'
    for c in checks(physics, **kwargs):
        if c.absolute:
            compare, tolerance = f'{c.twin - c.textbook:+.2f} {c.unit}', f'{c.tolerance} {c.unit}'
        else:
            compare, tolerance = f'{c.ratio:.3f}', f'{c.tolerance:.0%}'
        yield (f'| {c.name} | {c.fabric} | {c.twin:.3f} {c.unit} | {c.textbook:.3f} {c.unit} '
               f'| {compare} | {tolerance} | {"yes" if c.ok else "NO"} |')


def rigid_plate_swing(fabric='A', physics=None, duration=2.5) -> dict:
    """Swing of a rigid hinged plate along case 1 (the paper's p_c), as an ODE: a cross-check.

    The plate has the free hang's length, the fabric's mass and the model's added mass per
    area; the hinge follows the endpoint. Torque per unit width about the hinge:
    (mu + m_a) L^3 / 3 phi'' = -(mu + m_a) (a_c . n) L^2 / 2 - mu g sin(phi) L^2 / 2
    - int_0^L 0.5 rho C_n |u_n| u_n s ds, with n = (cos phi, sin phi) in x-z and u_n the
    normal velocity at s. Returns the peak tilt [deg] and its time [s since the motion start],
    the tilt at t_c and the back-swing after the stop.
    """
    from scipy.integrate import solve_ivp


    trajectory = make_trajectory(PAPER_CASES[0].paper_control)
    sheet = _sheet(fabric, physics)
    length, mu = free_hang(sheet), sheet.spec.area_density
    added = added_mass_per_area(sheet.spec, physics)
    rho, cn = sheet.aero.air_density, sheet.aero.normal
    s = np.linspace(0.0, length, 200)
    h = 1e-4

    def clamp(t):
        t = min(max(t, 0.0), trajectory.duration)
        v = trajectory.sample(np.array([t, min(t + h, trajectory.duration)]))[1][:, [0, 2]]
        return v[0], (v[1] - v[0]) / h if t < trajectory.duration else np.zeros(2)

    def rate(t, y):
        phi, omega = y
        velocity, acceleration = clamp(t)
        n = np.array([np.cos(phi), np.sin(phi)])
        u = velocity @ n + s * omega
        drag = np.trapezoid(-0.5 * rho * cn * np.abs(u) * u * s, s)
        torque = (drag - (mu + added) * (acceleration @ n) * length**2 / 2
                  - mu * G * np.sin(phi) * length**2 / 2)
        return [omega, torque / ((mu + added) * length**3 / 3)]

    solution = solve_ivp(rate, [0.0, duration], [0.0, 0.0], max_step=0.005, rtol=1e-7)
    t, tilt = solution.t, np.degrees(solution.y[0])
    peak, after = int(np.argmax(tilt)), t >= trajectory.duration
    return {'peak_tilt_deg': float(tilt[peak]), 'peak_time_s': float(t[peak]),
            'tilt_at_t_c_deg': float(np.interp(trajectory.control_time, t, tilt)),
            'back_swing_deg': float(-tilt[after].min()),
            'back_swing_time_s': float(t[after][np.argmin(tilt[after])])}
