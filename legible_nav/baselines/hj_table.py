"""
The HJ baseline's value table: grid, solve with ``hj_reachability``, disk cache, lookup.

Relative model (robot frame, docs/algorithm.md §7). State
``x = [x_rel, y_rel, theta_rel, v_h, v_r]``: the other agent's position in the robot's frame,
its heading minus the robot's heading, its speed and the robot's speed. Dynamics

    f(x, u) = [v_h cos(theta_rel) - v_r + omega y_rel,
               v_h sin(theta_rel) - omega x_rel,
               -omega, 0, a],

the robot controls ``u = [omega, a]`` in the box |omega| <= 1 rad/s, |a| <= 1.5 m/s^2, with
the robot's speed kept in [0, 1.5] m/s (the optimal ``a`` is set to 0 at the speed bounds, so
the robot can neither reverse nor speed up past v_max). The other agent walks at constant
velocity: no disturbance (the filter is the paper's "constant velocity assumption").

Value function. Target (collision) set ``l(x) = ||p_rel|| - r <= 0`` with r = 1 m (the sum of
both radii). ``V(x) = max_u min_{t in [0, T]} l(x(t))``: the backward reachable tube over the
horizon T = 2.5 s (the planning horizon), the robot maximising (avoiding). V < 0: a collision
within T cannot be avoided; V is roughly the best achievable clearance (m) over the next T.
Computed with ``hj_reachability`` 0.7 (JAX, CPU) at its default ``very_high`` accuracy (WENO5,
third-order TVD Runge-Kutta, global Lax-Friedrichs, CFL 0.75); ``low`` accuracy marks some
unavoidable head-on collisions safe and is refused for the filter. Because v_h has no
dynamics, the 5-D table is exactly a stack of 4-D tables, one per human speed: the 4-D problem
[x_rel, y_rel, theta_rel, v_r] is solved per v_h value (one JIT compile, v_h a traced
argument) and stacked.

Grid (default ``HJGridSpec``): x_rel, y_rel in [-6, 6] m, 41 nodes each (0.3 m); theta_rel
periodic in [-pi, pi), 16 nodes (22.5 deg); v_h in [0, 1.5] m/s, 10 nodes; v_r in [0, 1.5]
m/s, 10 nodes. Table axes in the order [x_rel, y_rel, theta_rel, v_h, v_r], float32, 10.8 MB.
The x/y domain is wide enough that the tube, and the filter's threshold, lie well inside
it (docs/deviations.md #20). Queries outside the x/y domain count as far and safe
(V = l(x) >= 5 m, zero gradient); speeds are clamped into the grid; theta_rel is wrapped into
the periodic dimension.

Cache. ``build_value_table(spec)`` solves and saves an ``.npz`` whose name carries the grid
and every parameter (``spec.filename()``) in ``cache_dir()``: env ``LEGIBLE_NAV_CACHE`` or
``~/.cache/legible_nav``. ``load_value_table`` reads it, building it first if missing.

Lookup (``ValueTable``). V and its gradient are read off the table by multilinear
interpolation; the gradient is the central difference of the interpolant with a step of one
grid spacing (one-sided at the speed bounds).

``hj_reachability`` and JAX are imported only inside the solve: they are heavy and an optional
extra, and loading a cached table needs numpy alone.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
import json
import math
import os
from pathlib import Path
import time

from legible_nav.core import dynamics
from legible_nav.core.params import check_range
import numpy as np


ACCURACIES = ('low', 'medium', 'high', 'very_high')
TABLE_FORMAT = 1                 # bump when the file layout or the model changes
CACHE_ENV = 'LEGIBLE_NAV_CACHE'
AXES = ('x_rel', 'y_rel', 'theta_rel', 'v_h', 'v_r')


def cache_dir() -> Path:
    """Return the value-table cache: env LEGIBLE_NAV_CACHE, else ~/.cache/legible_nav."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / '.cache' / 'legible_nav'


def _g(value: float) -> str:
    """Compact number for file names (6 -> '6', 2.5 -> '2.5')."""
    return f'{value:g}'


@dataclass(frozen=True)
class HJGridSpec:
    """Grid, domain, horizon, limits and accuracy of one value table."""

    shape: tuple[int, int, int, int, int] = (41, 41, 16, 10, 10)   # x, y, theta, v_h, v_r
    extent: float = 6.0              # x_rel, y_rel in [-extent, extent] (m)
    horizon: float = 2.5             # T of the backward reachable tube (s)
    collision_radius: float = 1.0    # r: l(x) = ||p_rel|| - r
    omega_max: float = 1.0           # robot yaw-rate bound (rad/s)
    accel_max: float = 1.5           # robot acceleration bound (m/s^2)
    robot_speed_max: float = 1.5     # v_r in [0, robot_speed_max]
    human_speed_max: float = 1.5     # v_h in [0, human_speed_max]
    accuracy: str = 'very_high'      # hj_reachability SolverSettings.with_accuracy

    def __post_init__(self) -> None:
        shape = tuple(int(n) for n in self.shape)
        if len(shape) != 5:
            raise ValueError(f'parameter shape = {self.shape!r} must have 5 entries '
                             f'{AXES}')
        object.__setattr__(self, 'shape', shape)
        for name, n, low in zip(AXES, shape, (5, 5, 4, 2, 2)):
            check_range(f'shape[{name}]', n, low, 401)
        check_range('collision_radius', self.collision_radius, 0.0, 10.0, low_open=True)
        check_range('extent', self.extent, 2.0 * self.collision_radius, 100.0, low_open=True)
        check_range('horizon', self.horizon, 0.0, 20.0, low_open=True)
        check_range('omega_max', self.omega_max, 0.0, 10.0, low_open=True)
        check_range('accel_max', self.accel_max, 0.0, 20.0, low_open=True)
        check_range('robot_speed_max', self.robot_speed_max, 0.0, 10.0, low_open=True)
        check_range('human_speed_max', self.human_speed_max, 0.0, 10.0, low_open=True)
        if self.accuracy not in ACCURACIES:
            raise ValueError(f'parameter accuracy = {self.accuracy!r} must be one of '
                             f'{ACCURACIES}')

    def filename(self) -> str:
        """Cache file name carrying the grid and every parameter."""
        return ('hj_value_' + 'x'.join(str(n) for n in self.shape)
                + f'_L{_g(self.extent)}_T{_g(self.horizon)}_r{_g(self.collision_radius)}'
                + f'_w{_g(self.omega_max)}_a{_g(self.accel_max)}'
                + f'_vr{_g(self.robot_speed_max)}_vh{_g(self.human_speed_max)}'
                + f'_{self.accuracy}_f{TABLE_FORMAT}.npz')

    def axes(self) -> tuple[np.ndarray, ...]:
        """Return the grid's coordinate vectors, theta without its periodic copy at +pi."""
        nx, ny, nth, nvh, nvr = self.shape
        return (np.linspace(-self.extent, self.extent, nx),
                np.linspace(-self.extent, self.extent, ny),
                -math.pi + 2.0 * math.pi * np.arange(nth) / nth,
                np.linspace(0.0, self.human_speed_max, nvh),
                np.linspace(0.0, self.robot_speed_max, nvr))

    def to_json(self) -> str:
        """Canonical JSON of the spec (stored in the table file)."""
        return json.dumps(asdict(self), sort_keys=True)


SMALL_GRID = HJGridSpec(shape=(21, 21, 9, 5, 5))   # solves in seconds: tests and trials


# ----------------------------------------------------------------------------- table build

def _relative_dynamics_class():
    """Define the hj_reachability dynamics of [x, y, theta, v_r] (v_h a traced value)."""
    # Heavy optional extra (JAX): imported only when a table is solved.
    import hj_reachability as hj
    import jax.numpy as jnp

    class RelativeDEU(hj.ControlAndDisturbanceAffineDynamics):
        """Robot-frame relative DEU vs a constant-velocity agent of speed v_h."""

        def __init__(self, v_h, spec: HJGridSpec) -> None:
            self.v_h = v_h
            self.v_max = spec.robot_speed_max
            controls = hj.sets.Box(jnp.array([-spec.omega_max, -spec.accel_max]),
                                   jnp.array([spec.omega_max, spec.accel_max]))
            no_disturbance = hj.sets.Box(jnp.zeros(1), jnp.zeros(1))
            super().__init__('max', 'min', controls, no_disturbance)

        def open_loop_dynamics(self, state, time):
            """Drift: the other's velocity minus the robot's, in the robot frame."""
            _, _, th, v_r = state
            return jnp.array([self.v_h * jnp.cos(th) - v_r, self.v_h * jnp.sin(th), 0.0, 0.0])

        def control_jacobian(self, state, time):
            """Columns for omega (frame rotation) and a (robot speed)."""
            x, y, _, _ = state
            return jnp.array([[y, 0.0], [-x, 0.0], [-1.0, 0.0], [0.0, 1.0]])

        def disturbance_jacobian(self, state, time):
            """No disturbance: the other agent keeps its velocity."""
            return jnp.zeros((4, 1))

        def optimal_control_and_disturbance(self, state, time, grad_value):
            """Bang-bang maximiser of grad V . f, with a held at the speed bounds."""
            control, disturbance = super().optimal_control_and_disturbance(
                state, time, grad_value)
            v_r = state[3]
            # The robot can neither reverse nor exceed v_max: no acceleration past the bounds.
            a = jnp.where((v_r <= 1e-6) & (control[1] < 0), 0.0, control[1])
            a = jnp.where((v_r >= self.v_max - 1e-6) & (a > 0), 0.0, a)
            return jnp.array([control[0], a]), disturbance

    return RelativeDEU


def solve_value_table(spec: HJGridSpec) -> np.ndarray:
    """Solve the backward reachable tube on the grid of spec: float32 array spec.shape."""
    os.environ.setdefault('JAX_PLATFORMS', 'cpu')
    # Heavy optional extra (JAX): imported only when a table is solved, after JAX_PLATFORMS.
    import hj_reachability as hj
    import jax
    import jax.numpy as jnp

    relative_deu = _relative_dynamics_class()
    xs, ys, _, speeds_h, _ = spec.axes()
    domain = hj.sets.Box(jnp.array([-spec.extent, -spec.extent, -math.pi, 0.0]),
                         jnp.array([spec.extent, spec.extent, math.pi, spec.robot_speed_max]))
    nx, ny, nth, nvh, nvr = spec.shape
    grid = hj.Grid.from_lattice_parameters_and_boundary_conditions(
        domain, (nx, ny, nth, nvr), periodic_dims=2)
    target = jnp.linalg.norm(grid.states[..., :2], axis=-1) - spec.collision_radius
    settings = hj.SolverSettings.with_accuracy(
        spec.accuracy, hamiltonian_postprocessor=hj.solver.backwards_reachable_tube)
    times = jnp.array([0.0, -spec.horizon])

    @jax.jit
    def solve_for_speed(v_h, grid, target):
        # v_h is traced, so the solver compiles once for every human speed.
        return hj.solve(settings, relative_deu(v_h, spec), grid, times, target,
                        progress_bar=False)[-1]

    slices = [np.asarray(solve_for_speed(jnp.float32(v_h), grid, target), np.float32)
              for v_h in speeds_h]
    # (x, y, theta, v_r) per v_h -> axes (x, y, theta, v_h, v_r)
    return np.stack(slices, axis=3)


def build_value_table(spec: HJGridSpec | None = None, directory: str | Path | None = None,
                      force: bool = False) -> 'ValueTable':
    """Solve the table of spec and save it in the cache (unless cached and not force)."""
    spec = spec if spec is not None else HJGridSpec()
    folder = Path(directory) if directory is not None else cache_dir()
    path = folder / spec.filename()
    if path.exists() and not force:
        return ValueTable.load(path, spec)
    start = time.perf_counter()
    values = solve_value_table(spec)
    seconds = time.perf_counter() - start
    folder.mkdir(parents=True, exist_ok=True)
    import hj_reachability      # already loaded by the solve; its version goes in the file
    meta = {'spec': json.loads(spec.to_json()), 'build_seconds': seconds,
            'hj_reachability': hj_reachability.__version__, 'format': TABLE_FORMAT,
            'axes': list(AXES)}
    # Write next to the target and rename, so a reader never sees a half-written table.
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp.npz')
    np.savez(tmp, values=values, meta=np.array(json.dumps(meta)))
    os.replace(tmp, path)
    return ValueTable(values, spec, path, meta)


def load_value_table(spec: HJGridSpec | None = None, directory: str | Path | None = None,
                     build: bool = True) -> 'ValueTable':
    """Return the cached table of spec, built first when missing and build is True."""
    spec = spec if spec is not None else HJGridSpec()
    folder = Path(directory) if directory is not None else cache_dir()
    path = folder / spec.filename()
    if path.exists():
        return ValueTable.load(path, spec)
    if not build:
        raise FileNotFoundError(f'no HJ value table {path}; build it with '
                                f'build_value_table() (python -m legible_nav hj-build)')
    return build_value_table(spec, folder)


# ----------------------------------------------------------------------------- table lookup

class ValueTable:
    """V on the grid of spec, with multilinear interpolation of V and its gradient."""

    def __init__(self, values: np.ndarray, spec: HJGridSpec, path: Path | None = None,
                 meta: dict | None = None) -> None:
        values = np.asarray(values, np.float32)
        if values.shape != spec.shape:
            raise ValueError(f'value table shape {values.shape} does not match the grid '
                             f'{spec.shape}')
        if not np.all(np.isfinite(values)):
            raise ValueError('value table holds non-finite values')
        self.values = values
        self.spec = spec
        self.path = path
        self.meta = meta or {}
        axes = spec.axes()
        self._lo = np.array([a[0] for a in axes])
        self._step = np.array([a[1] - a[0] for a in axes])
        self._shape = np.array(spec.shape)
        self._periodic = np.array([False, False, True, False, False])

    @classmethod
    def load(cls, path: str | Path, spec: HJGridSpec | None = None) -> 'ValueTable':
        """Read a table file; with spec, refuse a file built for another spec."""
        path = Path(path)
        with np.load(path, allow_pickle=False) as data:
            values = data['values']
            meta = json.loads(str(data['meta']))
        stored = dict(meta['spec'], shape=tuple(meta['spec']['shape']))
        stored_spec = HJGridSpec(**stored)
        if spec is not None and stored_spec != spec:
            raise ValueError(f'{path} was built for {stored_spec}, not {spec}')
        return cls(values, stored_spec, path, meta)

    def _interpolate(self, points: np.ndarray) -> np.ndarray:
        """Multilinear interpolation at points (Q, 5); speeds clamped, theta periodic."""
        pos = (points - self._lo) / self._step
        n = self._shape
        per = self._periodic
        pos = np.where(per, np.mod(pos, n), np.clip(pos, 0.0, n - 1.0))
        i0 = np.floor(pos).astype(np.int64)
        i0 = np.where(per, i0 % n, np.minimum(i0, n - 2))
        w1 = pos - i0
        i1 = np.where(per, (i0 + 1) % n, i0 + 1)
        out = np.zeros(len(points))
        for corner in range(32):
            bits = [(corner >> d) & 1 for d in range(5)]
            idx = tuple(np.where(b, i1[:, d], i0[:, d]) for d, b in enumerate(bits))
            weight = np.prod([np.where(b, w1[:, d], 1.0 - w1[:, d])
                              for d, b in enumerate(bits)], axis=0)
            out += weight * self.values[idx]
        return out

    def _clamp(self, rel: np.ndarray) -> np.ndarray:
        """Wrap theta into [-pi, pi) and clamp the speeds into the grid."""
        rel = np.array(rel, float).reshape(-1, 5)
        rel[:, 2] = dynamics.wrap_angle(rel[:, 2])
        rel[:, 3] = np.clip(rel[:, 3], 0.0, self.spec.human_speed_max)
        rel[:, 4] = np.clip(rel[:, 4], 0.0, self.spec.robot_speed_max)
        return rel

    def _inside(self, rel: np.ndarray) -> np.ndarray:
        ext = self.spec.extent
        return (np.abs(rel[:, 0]) <= ext) & (np.abs(rel[:, 1]) <= ext)

    def value(self, rel: np.ndarray) -> np.ndarray:
        """V at relative states (M, 5); outside the x/y domain the far value l(x)."""
        rel = self._clamp(rel)
        far = np.hypot(rel[:, 0], rel[:, 1]) - self.spec.collision_radius
        inside = self._inside(rel)
        out = far.copy()
        if np.any(inside):
            out[inside] = self._interpolate(rel[inside])
        return out

    def value_and_gradient(self, rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(V (M,), dV/dx (M, 5)); dV/dv_h is left 0 (v_h has no dynamics)."""
        rel = self._clamp(rel)
        m = len(rel)
        value = np.hypot(rel[:, 0], rel[:, 1]) - self.spec.collision_radius
        grad = np.zeros((m, 5))
        inside = np.flatnonzero(self._inside(rel))
        if inside.size == 0:
            return value, grad
        pts = rel[inside]
        k = len(pts)
        dims = (0, 1, 2, 4)
        lo_dom = self._lo
        hi_dom = self._lo + self._step * (self._shape - 1)
        queries = [pts]
        spans = []
        for d in dims:
            plus, minus = pts.copy(), pts.copy()
            plus[:, d] += self._step[d]
            minus[:, d] -= self._step[d]
            if not self._periodic[d]:
                # One-sided at the bounds (v_r); x/y beyond the domain read the edge value.
                plus[:, d] = np.minimum(plus[:, d], hi_dom[d])
                minus[:, d] = np.maximum(minus[:, d], lo_dom[d])
            queries += [plus, minus]
            spans.append(np.maximum(plus[:, d] - minus[:, d], 1e-12))
        vals = self._interpolate(np.concatenate(queries)).reshape(1 + 2 * len(dims), k)
        value[inside] = vals[0]
        for j, d in enumerate(dims):
            grad[inside, d] = (vals[1 + 2 * j] - vals[2 + 2 * j]) / spans[j]
        return value, grad

    def right_turn_derivative(self, rel: np.ndarray) -> float:
        """
        One-sided dV/domega along a right turn (omega < 0), per unit of |omega|.

        Moves the relative state one theta step along the flow of omega = -1 (which rotates
        the other agent's position and heading the other way in the robot frame).
        """
        rel = self._clamp(rel)[0]
        h = float(self._step[2])          # one theta grid step, as an angle turned
        c, s = math.cos(h), math.sin(h)
        turned = rel.copy()
        # Robot yawed by -h: the other's position rotates by +h in the robot frame.
        turned[0] = c * rel[0] - s * rel[1]
        turned[1] = s * rel[0] + c * rel[1]
        turned[2] = rel[2] + h
        both = self.value(np.stack([rel, turned]))
        return float((both[1] - both[0]) / h)
