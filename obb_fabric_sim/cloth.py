"""Cloth physics of the twin: a clamped rectangular sheet, vectorized XPBD in NumPy.

The sheet is a regular grid of ny x nx nodes [m, base_link]. Row 0 and row 1 lie in the clamp:
they move rigidly with the clamp and so also fix the tangent of the fabric where it leaves the
clamp's lip (row 1). Per substep of length `dt`:

1. forces: gravity; per-triangle aerodynamics against the relative air velocity (normal
   pressure force 0.5 rho C_n A |v_n| v_n n, whose component across the flow is the lift of an
   inclined plate, plus tangential skin friction 0.5 rho C_f A |v_t| v_t); linear isometric
   bending, energy 0.5 B sum |second difference / h^2|^2 * (the node's share of the area)
   along rows and columns;
2. semi-implicit velocity update and prediction, the clamp rows set to the clamp pose;
3. XPBD distance constraints (structural and shear, compliance = 1 / stiffness), solved as
   Gauss-Seidel over independent sets: every set is a matching of disjoint node pairs, so each
   set is a single vectorized update on strided views of the position array;
4. the air's acceleration reaction (added mass, `SheetPhysics.added_mass`) through the
   generalized inverse mass W = (I - kappa n n^T) / m of each free node, kappa = m_a / (m +
   m_a): the forces' acceleration relative to the air loses kappa of its normal part, and the
   XPBD passes move the nodes along W times the constraint gradient (taken implicitly: m_a is
   5 times fabric A's mass, an explicit force would be unstable; through the constraints, the
   tension's normal component, which swings a hanging sheet back, is resisted by it too);
5. box obstacles (and with 'v2' the clamp tool and the flange) push penetrating nodes out
   through the nearest face (no friction);
6. velocities from the position change.

Two models (`PHYSICS`): 'v2', the default, which the shipped 2D models are trained on (added
mass of the air, the clamped band in metres, the edge columns' rigidity their half width, no
global damping, substeps short enough that the sheet's numerical sag at rest is under 0.1 %),
validated against textbook cases in `obb_fabric_sim.validation` (docs/digital-twin.md), and
'v1', the earlier twin, which the 3D T-shirt model is trained on (1 ms substeps, one constraint
pass, no added mass, a global damping in the fixed frame, the clamped band one row spacing,
edge columns with the full width's bending rigidity).
No self-collision: a hanging sheet in this task does not fold onto itself.
"""

from dataclasses import dataclass

import numpy as np

from obb_fabric_sim.fabrics import FabricSpec

GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class AeroParams:
    """Aerodynamic coefficients of the sheet's triangles (dimensionless) and air density."""

    #: Normal-force coefficient of a flat plate (C_n ~ 1.2 at high incidence).
    normal: float = 1.2
    #: Tangential skin-friction coefficient.
    tangential: float = 0.02
    #: Air density [kg/m^3] (0: vacuum, which also removes the added mass).
    air_density: float = 1.2


#: Height of the fabric held inside the clamp, above its lip [m] (the 'v2' model; 'v1' clamps
#: one row spacing, which is this for size M at 21 rows).
CLAMP_BAND = 0.02075


@dataclass(frozen=True)
class SheetPhysics:
    """Numerical and physical choices of one cloth model (see the module docstring)."""

    name: str
    #: Substep [s] and constraint passes per substep.
    dt: float
    iterations: int
    #: Default grid: nodes across the width and down the height (rows 0 and 1 clamped).
    nx: int
    ny: int
    #: Added mass of the air per unit area in units of plate theory's rho pi b / 4 (b: the
    #: sheet's width; the 2D potential flow about a plate accelerating normal to itself,
    #: applied strip by strip down the sheet); 0 = none.
    added_mass: float
    #: Velocity damping in the fixed frame [1/s] ('v1' only: it acts as drag on a moving clamp).
    global_damping: float
    #: Clamped band [m] above the lip, or None for one row spacing ('v1').
    clamp_band: float | None
    #: Bending rigidity of the edge columns (rows) scaled by their half width (height).
    edge_bending: bool
    #: The flat plate's normal-force coefficient C_n.
    normal_coefficient: float
    #: Every how many substeps the air's forces and the normals of the added mass are
    #: evaluated anew (held in between: they change on the swing's time scale).
    force_every: int = 1
    #: Every how many substeps SimCell checks contact and clearance.
    contact_every: int = 1
    #: Whether SimCell's fabric collides with the clamp tool and the robot flange.
    tool_collision: bool = False
    #: Size of the hard-to-estimate factors at variation 1, relative to disturbances.py's
    #: (calibrated per model to the paper's Fig. 10 spread; docs/digital-twin.md).
    factor_scale: float = 1.0


PHYSICS = {
    'v1': SheetPhysics('v1', dt=1e-3, iterations=1, nx=15, ny=21, added_mass=0.0,
                       global_damping=0.2, clamp_band=None, edge_bending=False,
                       normal_coefficient=1.2),
    'v2': SheetPhysics('v2', dt=2.5e-4, iterations=1, nx=15, ny=21, added_mass=1.0,
                       global_damping=0.0, clamp_band=CLAMP_BAND, edge_bending=True,
                       normal_coefficient=1.17, force_every=4, contact_every=4,
                       tool_collision=True, factor_scale=0.25),
}
#: The twin's default model (models/obb_transformer.pt and obb_lstm.pt are trained on it).
DEFAULT_PHYSICS = 'v2'


def physics_by_name(physics) -> SheetPhysics:
    """Return a SheetPhysics as is, or the one of PHYSICS named (None: DEFAULT_PHYSICS)."""
    if isinstance(physics, SheetPhysics):
        return physics
    name = DEFAULT_PHYSICS if physics is None else physics
    if name not in PHYSICS:
        raise ValueError(f'unknown twin physics {name!r}: expected one of {sorted(PHYSICS)}')
    return PHYSICS[name]


def _dot(a, b):
    """Row-wise dot product over the last axis."""
    return np.einsum('...i,...i->...', a, b)


def _cross(a, b):
    """Cross product over the last axis (np.cross is slow on small arrays)."""
    out = np.empty_like(a)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


class Box:
    """An axis-aligned box obstacle [m, base_link].

    Corners (3,), or (..., 1, 3) for one box per member of a batch (against points (..., N,
    3)).
    """

    def __init__(self, min_corner, max_corner):
        self.min_corner = np.asarray(min_corner, dtype=float)
        self.max_corner = np.asarray(max_corner, dtype=float)
        if self.min_corner.ndim < 2:
            self.min_corner = self.min_corner.reshape(3)
            self.max_corner = self.max_corner.reshape(3)
            #: Corners of the box that holds every member's [m] (the box itself unless batched).
            self.low, self.high = self.min_corner, self.max_corner
        else:
            self.low = self.min_corner.reshape(-1, 3).min(axis=0)
            self.high = self.max_corner.reshape(-1, 3).max(axis=0)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points (..., 3) to the box [m]: negative inside."""
        beyond = np.maximum(self.min_corner - points, points - self.max_corner)
        outside = np.maximum(beyond, 0.0)
        inside = np.minimum(np.max(beyond, axis=-1), 0.0)
        return np.sqrt(_dot(outside, outside)) + inside

    def push_out(self, points: np.ndarray, margin: float) -> None:
        """Move points (..., N, 3) within `margin` of the box out through the nearest face."""
        low = points - (self.min_corner - margin)
        high = (self.max_corner + margin) - points
        inside = np.all((low > 0) & (high > 0), axis=-1)
        if not inside.any():
            return
        lo, hi = low[inside], high[inside]
        depth = np.minimum(lo, hi)
        axis = np.argmin(depth, axis=-1)
        rows = np.arange(axis.size)
        sign = np.where(lo[rows, axis] < hi[rows, axis], -1.0, 1.0)
        moved = points[inside]
        moved[rows, axis] += sign * depth[rows, axis]
        points[inside] = moved


class ClothSheet:
    """A rectangular fabric hanging from a clamped top edge, simulated with XPBD.

    spec: the fabric; attach_point: the middle of the clamp's lip [m] (a leading batch axis
    makes a batch of sheets); width_axis: unit vector of the clamped edge in base_link
    ((0, 1, 0): the face is perpendicular to the x direction of travel, the default; (1, 0, 0):
    the face lies in the x-z plane); hang_axis: direction in which the free fabric leaves the
    clamp at rest ((0, 0, -1): hanging, the default; a horizontal one clamps it as a
    cantilever, ASTM D1388); physics: a SheetPhysics or its name (None: DEFAULT_PHYSICS);
    nx, ny: nodes across the width and down the height (row 0 and 1 clamped), dt: substep [s]
    (None: the physics' defaults); aero: the coefficients (None: C_n of the physics);
    mass_factors: (ny, nx) multipliers of the nodes' masses (non-uniform fabric), or (..., ny,
    nx) per member of a batch; bending_factor, stiffness_factor, drag_factor: multipliers of the
    spec's bending and in-plane stiffness and of aero's normal-force coefficient, scalars or
    one per member (an array of the batch's shape: a batch of independent fabrics).
    """

    def __init__(self, spec: FabricSpec, attach_point, width_axis=(0.0, 1.0, 0.0), nx=None,
                 ny=None, dt=None, aero: AeroParams | None = None, mass_factors=None,
                 bending_factor=1.0, stiffness_factor=1.0, physics=None,
                 hang_axis=(0.0, 0.0, -1.0), drag_factor=1.0):
        self.physics = model = physics_by_name(physics)
        self.spec = spec
        self.nx, self.ny = nx or model.nx, ny or model.ny
        nx, ny = self.nx, self.ny
        self.dt = float(dt or model.dt)
        self.aero = aero or AeroParams(normal=model.normal_coefficient)
        #: Leading batch shape (() for one sheet).
        self.batch = np.shape(attach_point)[:-1]
        self._normal_coefficient = self.aero.normal * self._member(drag_factor, 3)
        self.damping = model.global_damping
        self.hx = spec.width / (nx - 1)
        if model.clamp_band is None:
            self.hy = spec.height / (ny - 1)
        else:
            # Rows 1..ny-1 divide the free hang; row 0 is a clamped row one spacing above.
            self.hy = (spec.height - model.clamp_band) / (ny - 2)
        width_axis = np.asarray(width_axis, dtype=float)
        width_axis /= np.linalg.norm(width_axis)
        hang_axis = np.asarray(hang_axis, dtype=float)
        hang_axis /= np.linalg.norm(hang_axis)
        across = (np.arange(nx) - (nx - 1) / 2) * self.hx
        down = (np.arange(ny) - 1) * self.hy
        #: Rest shape relative to the attach point (row 1, middle) [m]: (ny, nx, 3).
        self.rest = across[None, :, None] * width_axis + down[:, None, None] * hang_axis
        self.x = self.rest + np.asarray(attach_point, dtype=float)[..., None, None, :]
        self.v = np.zeros_like(self.x)
        self.mass = np.broadcast_to(self._lumped_masses(mass_factors), self.batch + (ny, nx)).copy()
        self.inv_mass = np.zeros(self.mass.shape)
        self.inv_mass[..., 2:, :] = 1.0 / self.mass[..., 2:, :]
        self._weight = self.mass[..., None] * GRAVITY
        self._constraints = self._build_constraints(stiffness_factor)
        # Linear bending stiffness per direction [N/m]: B * the node's share of the area / h^4.
        bending = spec.bending_rigidity * self._member(bending_factor, 3)
        self._bend_rows = bending * self.hy / self.hx**3
        self._bend_cols = bending * self.hx / self.hy**3
        if model.edge_bending:
            self._bend_rows = self._bend_rows * self._row_weights()[:, None, None]
            # The lip's curvature counts twice: with row 0 fixed, that is the clamped end's
            # reflected ghost node (x_0 = x_2 - 2 h t), which makes the clamp second-order.
            lip = np.ones((ny - 2, 1, 1))
            lip[0] = 2.0
            self._bend_cols = self._bend_cols * lip * self._column_weights()[None, :, None]
        #: Share of each node's normal acceleration the added mass removes: m_a / (m + m_a).
        self._added_mass_share = None
        added = (model.added_mass * self.aero.air_density * np.pi * spec.width / 4.0
                 * self.hx * self.hy * np.outer(self._row_weights(), self._column_weights()))
        if model.added_mass and self.aero.air_density:
            self._added_mass_share = (added / (self.mass + added))[..., 2:, :, None]
            self._added_mass_ratio = (added / self.mass)[..., 2:, :, None]
            self._kappa_full = np.zeros(self.mass.shape + (1,))
            self._kappa_full[..., 2:, :, :] = self._added_mass_share
        self._air_previous = None
        self._substeps = 0
        self._force = self._normals = self._normal_rate = self._air_sets = None
        self._air_static = None
        self.obstacles: list[Box] = []
        #: Boxes the fabric is pushed out of but whose contact is no obstacle's (the tool).
        self.tool: list[Box] = []
        self.contact_margin = 0.5 * spec.thickness + 2e-4

    def _member(self, value, trailing: int):
        """Return a factor as is when scalar, else shaped (batch..., 1 x trailing)."""
        if np.ndim(value) == 0:
            return value
        value = np.asarray(value, dtype=float)
        if value.shape != self.batch:
            raise ValueError(f'a per-member factor has shape {value.shape}, the batch '
                             f'{self.batch}')
        return value.reshape(self.batch + (1,) * trailing)

    def _row_weights(self) -> np.ndarray:
        """Each row's share (ny,) of one row spacing (the free hang's last row: half)."""
        weight = np.ones(self.ny)
        weight[[0, -1]] = 0.5
        return weight

    def _column_weights(self) -> np.ndarray:
        """Each column's share (nx,) of one column spacing (the two edges: half)."""
        weight = np.ones(self.nx)
        weight[[0, -1]] = 0.5
        return weight

    def _lumped_masses(self, factors) -> np.ndarray:
        """Node masses [kg]: each node carries its share of the surrounding cells."""
        mass = self.spec.area_density * self.hx * self.hy * np.outer(
            self._row_weights(), self._column_weights())
        return mass if factors is None else mass * factors

    def _build_constraints(self, stiffness_factor):
        """Build independent sets of distance constraints.

        Each: (index a, index b, rest, 1 / (w_a + w_b + alpha), alpha, w_a, w_b), with
        alpha = compliance / dt^2.
        """
        nx, ny, hx, hy = self.nx, self.ny, self.hx, self.hy
        stiffness_factor = self._member(stiffness_factor, 2)
        stretch = self.spec.stretch_stiffness * stiffness_factor
        shear = self.spec.shear_stiffness * stiffness_factor
        diagonal = np.hypot(hx, hy)
        sets = []
        for o in (0, 1):
            # Horizontal (warp) pairs from row 2, vertical (weft) and shear pairs from row 1.
            sets.append(((slice(2, ny), slice(o, nx - 1, 2)), (slice(2, ny), slice(o + 1, nx, 2)),
                         hx, stretch * hy / hx))
            sets.append(((slice(1 + o, ny - 1, 2), slice(None)),
                         (slice(2 + o, ny, 2), slice(None)), hy, stretch * hx / hy))
            sets.append(((slice(1 + o, ny - 1, 2), slice(0, nx - 1)),
                         (slice(2 + o, ny, 2), slice(1, nx)), diagonal, shear))
            sets.append(((slice(1 + o, ny - 1, 2), slice(1, nx)),
                         (slice(2 + o, ny, 2), slice(0, nx - 1)), diagonal, shear))
        built = []
        for sa, sb, rest, stiffness in sets:
            # Indexed from the right, so that a leading batch axis passes through.
            wa, wb = self.inv_mass[(Ellipsis, *sa)], self.inv_mass[(Ellipsis, *sb)]
            alpha = 1.0 / (stiffness * self.dt**2)
            ia, ib = (Ellipsis, *sa, slice(None)), (Ellipsis, *sb, slice(None))
            built.append((ia, ib, rest, 1.0 / (wa + wb + alpha), alpha, wa[..., None],
                          wb[..., None]))
        return built

    def clamp_positions(self, attach_point, yaw=0.0) -> np.ndarray:
        """Positions (..., 2, nx, 3) of the clamped rows for attach points [m] and yaws [rad].

        attach_point (..., 3) and yaw (scalar or (...)) per member of a batch.
        """
        rest = self.rest[:2]
        if np.ndim(yaw):
            c, s = np.cos(yaw)[..., None, None], np.sin(yaw)[..., None, None]
            x, y = rest[..., 0], rest[..., 1]
            rest = np.stack(np.broadcast_arrays(x * c - y * s, x * s + y * c, rest[..., 2]),
                            axis=-1)
        elif yaw:
            c, s = np.cos(yaw), np.sin(yaw)
            rest = rest @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])
        return rest + np.asarray(attach_point, dtype=float)[..., None, None, :]

    def forces(self, air_velocity) -> np.ndarray:
        """Total external and bending force on every node (ny, nx, 3) [N]."""
        force = self._external_forces(air_velocity)
        self._add_bending(force)
        return force

    def _external_forces(self, air_velocity) -> np.ndarray:
        """Gravity and aerodynamic force on every node (ny, nx, 3) [N]."""
        force = np.broadcast_to(self._weight, self.x.shape).copy()
        self._add_aerodynamics(force, air_velocity)
        return force

    def _add_aerodynamics(self, force, air_velocity) -> None:
        """Per-triangle normal pressure and skin friction against the relative air velocity."""
        x, v = self.x[..., 1:, :, :], self.v[..., 1:, :, :]
        a, b, c, d = x[..., :-1, :-1, :], x[..., :-1, 1:, :], x[..., 1:, :-1, :], x[..., 1:, 1:, :]
        va, vb = v[..., :-1, :-1, :], v[..., :-1, 1:, :]
        vc, vd = v[..., 1:, :-1, :], v[..., 1:, 1:, :]
        # Two triangles per quad: (a, b, c) and (d, c, b); stacked on a new leading axis.
        cross = np.stack((_cross(b - a, c - a), _cross(c - d, b - d)))
        twice_area = np.sqrt(_dot(cross, cross))[..., None]
        normal = cross / twice_area
        relative = np.asarray(air_velocity) - np.stack((va + vb + vc, vd + vc + vb)) / 3.0
        v_normal = _dot(relative, normal)[..., None]
        tangential = relative - v_normal * normal
        speed_t = np.sqrt(_dot(tangential, tangential))[..., None]
        q = 0.25 * self.aero.air_density * twice_area / 3.0  # 0.5 rho A, shared by 3 nodes
        share = q * (self._normal_coefficient * np.abs(v_normal) * v_normal * normal
                     + self.aero.tangential * speed_t * tangential)
        f = force[..., 1:, :, :]
        f[..., :-1, :-1, :] += share[0]
        f[..., :-1, 1:, :] += share[0] + share[1]
        f[..., 1:, :-1, :] += share[0] + share[1]
        f[..., 1:, 1:, :] += share[1]

    def _add_bending(self, force) -> None:
        """Linear isometric bending: minus the gradient of k |second difference|^2 / 2."""
        x = self.x
        rows = self._bend_rows * (x[..., :-2, :] - 2.0 * x[..., 1:-1, :] + x[..., 2:, :])
        force[..., :-2, :] -= rows
        force[..., 1:-1, :] += 2.0 * rows
        force[..., 2:, :] -= rows
        cols = self._bend_cols * (x[..., :-2, :, :] - 2.0 * x[..., 1:-1, :, :] + x[..., 2:, :, :])
        force[..., :-2, :, :] -= cols
        force[..., 1:-1, :, :] += 2.0 * cols
        force[..., 2:, :, :] -= cols

    def node_normals(self) -> np.ndarray:
        """Return unit normals (..., ny - 2, nx, 3) of the free rows.

        Each node's is the sum of its (up to four) cells' area vectors (the cross product of
        the cell's diagonals), so that a zigzag of the nodes, which central differences do
        not see, turns it.
        """
        x = self.x[..., 1:, :, :]
        cells = _cross(x[..., 1:, 1:, :] - x[..., :-1, :-1, :],
                       x[..., 1:, :-1, :] - x[..., :-1, 1:, :])
        normal = np.zeros_like(x)
        normal[..., :-1, :-1, :] += cells
        normal[..., :-1, 1:, :] += cells
        normal[..., 1:, :-1, :] += cells
        normal[..., 1:, 1:, :] += cells
        normal = normal[..., 1:, :, :]
        return normal / np.sqrt(_dot(normal, normal))[..., None]

    def _along_normal(self, vectors) -> np.ndarray:
        """Return kappa (n . vectors) n per node (zero on the clamp rows): W's normal part."""
        out = np.zeros_like(vectors)
        free = vectors[..., 2:, :, :]
        normal = self._normals
        out[..., 2:, :, :] = self._added_mass_share * _dot(free, normal)[..., None] * normal
        return out

    def _turning_force(self) -> np.ndarray:
        """Return -M'v / 2 per unit mass on the free nodes, M = m (I + r n n^T), r = m_a / m.

        The added mass turns with the sheet; with this term the kinetic energy v^T M v / 2 of
        sheet and air changes only by the forces' work (M v' = F - M' v / 2), where the
        velocity form alone (M v' = F) gains or loses m_a v_n (v . n') as the normals turn.
        """
        v = self.v[..., 2:, :, :] - (0.0 if self._air_previous is None else self._air_previous)
        n, rate = self._normals, self._normal_rate
        return -0.5 * self._added_mass_ratio * (rate * _dot(v, n)[..., None]
                                                + n * _dot(rate, v)[..., None])

    def _project(self, p) -> None:
        """XPBD passes over the constraint sets with the nodes' scalar inverse masses."""
        iterations = self.physics.iterations
        multipliers = [0.0] * len(self._constraints)
        for _ in range(iterations):
            for k, (sa, sb, rest, scale, alpha, wa, wb) in enumerate(self._constraints):
                a, b = p[sa], p[sb]
                d = b - a
                length = np.sqrt(_dot(d, d))
                # XPBD: delta lambda = -(C + alpha lambda) / (w_a + w_b + alpha).
                if iterations > 1:
                    step = ((length - rest) + alpha * multipliers[k]) * scale
                    multipliers[k] = multipliers[k] - step
                else:
                    step = (length - rest) * scale
                correction = d * (step / length)[..., None]
                a += wa * correction
                b -= wb * correction

    def _air_constraints(self) -> list:
        """Per constraint set, what W's projection needs while the normals are held.

        Each: (index a, index b, rest, alpha, w_a + w_b + alpha, w_a, w_b, w_a kappa_a,
        w_b kappa_b, stack (d, n_a, n_b), kappa_a n_a, kappa_b n_b) in the solver's layout
        (`_solver_layout`): the scalars (m, k, batch...), the vectors (3, m, k, batch...),
        indexed into positions in that layout; d (the constraint's vector b - a) is written
        into the stack by the projection.
        """
        layout = self._solver_layout
        if self._air_static is None:
            kappa = self._kappa_full[..., 0]
            self._air_static = []
            for sa, sb, rest, _scale, alpha, wa, wb in self._constraints:
                rows_a, rows_b = sa[-3:-1], sb[-3:-1]
                ia, ib = (slice(None), *rows_a, Ellipsis), (slice(None), *rows_b, Ellipsis)
                wa, wb = wa[..., 0], wb[..., 0]
                total = wa + wb + alpha
                if np.ndim(alpha):
                    alpha = layout(np.broadcast_to(alpha, total.shape))
                stack = np.zeros((3, 3) + layout(self.x, vector=True)[ia].shape[1:])
                self._air_static.append((ia, ib, rest, alpha, layout(total), layout(wa),
                                         layout(wb), layout(wa * kappa[(Ellipsis, *rows_a)]),
                                         layout(wb * kappa[(Ellipsis, *rows_b)]), stack))
        normal = np.zeros((3, self.ny, self.nx) + self.batch)
        normal[:, 2:] = layout(self._normals, vector=True)
        weighted = layout(self._kappa_full[..., 0]) * normal
        built = []
        for static in self._air_static:
            ia, ib, stack = static[0], static[1], static[-1]
            stack[1], stack[2] = normal[ia], normal[ib]
            built.append((*static, weighted[ia], weighted[ib]))
        return built

    def _project_in_air(self, p) -> None:
        """XPBD passes with the generalized inverse mass W = (I - kappa n n^T) / m per node.

        For a distance constraint along u: w = u^T W u = (1 - kappa (n . u)^2) / m, and a node
        moves along W u = (u - kappa (n . u) n) / m, so the constraint holds after the pass
        while the air's added mass resists the normal part of the correction. The positions
        are solved in `_solver_layout`.
        """
        if self._air_sets is None:
            self._air_sets = self._air_constraints()
        iterations = self.physics.iterations
        multipliers = [0.0] * len(self._air_sets)
        q = np.ascontiguousarray(self._solver_layout(p, vector=True))
        for _ in range(iterations):
            for k, (ia, ib, rest, alpha, total, wa, wb, wka, wkb, stack, kna,
                    knb) in enumerate(self._air_sets):
                a, b = q[ia], q[ib]
                d = np.subtract(b, a, out=stack[0])
                # d . d, n_a . d and n_b . d in one call.
                dots = np.einsum('i...,ji...->j...', d, stack)
                length = np.sqrt(dots[0])
                # n . u at both ends (u = d / length), then w + alpha.
                ca, cb = dots[1] / length, dots[2] / length
                w_alpha = total - (wka * ca * ca + wkb * cb * cb)
                if iterations > 1:
                    step = ((length - rest) + alpha * multipliers[k]) / w_alpha
                    multipliers[k] = multipliers[k] - step
                else:
                    step = (length - rest) / w_alpha
                # Each end moves by (w step) (u - kappa c n).
                sa, sb = wa * step, wb * step
                a += (sa / length) * d - (sa * ca) * kna
                b -= (sb / length) * d - (sb * cb) * knb
        self._solver_layout(p, vector=True)[...] = q

    def _solver_layout(self, array, vector=False) -> np.ndarray:
        """Return a view of a per-node array (batch..., ny, nx[, 3]) as ([3,] ny, nx, batch...).

        Components first: numpy's per-call cost dominates on arrays this small, and a
        trailing axis of 3 makes every call several times slower; a batch last, so that the
        innermost loop of every call runs over the members, contiguous.
        """
        nb, nd = len(self.batch), np.ndim(array)
        node_axes = tuple(range(nb, nd - 1)) if vector else tuple(range(nb, nd))
        return np.transpose(array, ((nd - 1,) if vector else ()) + node_axes + tuple(range(nb)))

    def substep(self, clamp_rows, air_velocity) -> None:
        """Advance one substep dt with the clamp rows (..., 2, nx, 3) at their end-of-step pose.

        air_velocity: (3,), or (..., 3) per member of a batch [m/s, base_link].
        """
        dt = self.dt
        fresh = self._substeps % self.physics.force_every == 0
        self._substeps += 1
        air = np.asarray(air_velocity, dtype=float)
        air = air.reshape(air.shape[:-1] + (1, 1, 3))
        if fresh:
            self._force = self._external_forces(air)
        force = self._force.copy()
        self._add_bending(force)
        if self._added_mass_share is None:
            self.v = self.v + dt * force * self.inv_mass[..., None]
        else:
            if fresh:
                normals = self.node_normals()
                self._normal_rate = (np.zeros_like(normals) if self._normals is None else
                                     (normals - self._normals) / (self.physics.force_every * dt))
                self._normals = normals
                self._air_sets = None
            # The generalized inverse mass W = (I - kappa n n^T) / m of the sheet in air, on the
            # forces' acceleration relative to the air's.
            air_acceleration = (0.0 if self._air_previous is None
                                else (air - self._air_previous) / dt)
            relative = force * self.inv_mass[..., None] - air_acceleration
            relative[..., 2:, :, :] += self._turning_force()
            self.v = self.v + dt * (relative - self._along_normal(relative)) + dt * air_acceleration
        self._air_previous = air
        if self.damping:
            self.v *= 1.0 - self.damping * dt
        p = self.x + dt * self.v
        p[..., :2, :, :] = clamp_rows
        if self._added_mass_share is None:
            self._project(p)
        else:
            self._project_in_air(p)
        boxes = self.obstacles + self.tool
        if boxes:
            free = p[..., 2:, :, :].reshape(self.batch + (-1, 3))
            # The free nodes' bounding box against every box first: usually it meets none
            # (a node inside a box is inside the bounding box too).
            low = np.array([box.low for box in boxes]) - self.contact_margin
            high = np.array([box.high for box in boxes]) + self.contact_margin
            nodes = free.reshape(-1, 3)
            near = np.all((nodes.max(axis=0) > low) & (nodes.min(axis=0) < high), axis=-1)
            if near.any():
                for box in boxes[int(np.argmax(near)):]:
                    box.push_out(free, self.contact_margin)
                p[..., 2:, :, :] = free.reshape(p[..., 2:, :, :].shape)
        self.v = (p - self.x) / dt
        self.x = p

    def surface_samples(self) -> np.ndarray:
        """Points (..., N, 3) on the free sheet for distance checks: nodes, edge midpoints, centres.

        Spacing half the grid's (about 10 mm), so a distance is overestimated by under 1 mm
        for clearances of 15 mm and more.
        """
        x = self.x[..., 1:, :, :]
        mid_rows = 0.5 * (x[..., :, :-1, :] + x[..., :, 1:, :])
        mid_cols = 0.5 * (x[..., :-1, :, :] + x[..., 1:, :, :])
        centres = 0.5 * (mid_rows[..., :-1, :, :] + mid_rows[..., 1:, :, :])
        batch = x.shape[:-3] + (-1, 3)
        return np.concatenate([a.reshape(batch) for a in (x, mid_rows, mid_cols, centres)],
                              axis=-2)

    def triangles(self) -> np.ndarray:
        """Triangle indices (T, 3) into the flattened nodes of the free sheet (rows 1..)."""
        rows, cols = self.ny - 1, self.nx
        idx = (np.arange(rows * cols).reshape(rows, cols) + cols)
        a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
        return np.concatenate([np.stack((a, b, c), -1).reshape(-1, 3),
                               np.stack((d, c, b), -1).reshape(-1, 3)]).astype(np.int32)
