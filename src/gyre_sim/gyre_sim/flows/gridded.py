"""A flow from data: u, v on a (time, y, x) grid in a CF-convention NetCDF or Zarr file.

Variables are found by their CF standard names (eastward_sea_water_velocity /
northward_sea_water_velocity, eastward_wind / northward_wind, ...) or by the names given;
coordinates are time / y / x in metres (or km), or lat / lon in degrees, turned into a local
metric frame (equirectangular about the grid's south-west corner, R = 6,371 km). Units are
checked (velocity m s-1 or m/s, coordinates m, km or degrees, time in seconds or a CF
datetime), coordinates must be strictly monotonic, and a field that is NaN everywhere is
refused; each refusal names the file and the variable.

Interpolation: bilinear in space and linear in time (first order in each; exact for fields
linear in x, y and t), with the vorticity taken from the same bilinear interpolant
(dv/dx - du/dy of the interpolated velocity, so the two agree). Cells with a NaN corner in the
first frame are walls (land): their velocity is zero and Flow.is_wall says so. Outside the
grid's extent a point takes the value at the nearest edge. Time is clamped to the record or
periodic (the period one frame step longer than the record), as the user chooses.

A grid periodic in x or y (the file's attribute gyre_periodic = 'x y', as the turbulence
generator writes, or periodic='xy' given) wraps: its first column (row) is repeated one grid
step past the last, so the domain is the whole periodic box.

Frames are read from the file on demand (xarray's lazy backends) and at most `cache_frames`
are kept in memory, so a file larger than memory is sampled with memory bounded by a few
frames.
"""
from __future__ import annotations

import bisect
import collections
import hashlib
import math
import pathlib

import numpy as np

from gyre_sim.flows.base import Flow, FlowFields

U_NAMES = ('eastward_sea_water_velocity', 'surface_eastward_sea_water_velocity',
           'eastward_wind', 'x_sea_water_velocity', 'x_wind')
V_NAMES = ('northward_sea_water_velocity', 'surface_northward_sea_water_velocity',
           'northward_wind', 'y_sea_water_velocity', 'y_wind')
SPEED_UNITS = {'m s-1': 1.0, 'm/s': 1.0, 'm s^-1': 1.0, 'meter second-1': 1.0,
               'metre second-1': 1.0, 'meters per second': 1.0, 'cm s-1': 0.01,
               'cm/s': 0.01, 'knots': 0.514444}
LENGTH_UNITS = {'m': 1.0, 'meter': 1.0, 'metre': 1.0, 'meters': 1.0, 'metres': 1.0,
                'km': 1000.0, 'kilometer': 1000.0, 'kilometre': 1000.0}
DEGREE_UNITS = ('degrees_east', 'degrees_north', 'degree_east', 'degree_north', 'degrees',
                'degree', 'degE', 'degN')
EARTH_RADIUS = 6_371_000.0
TIME_MODES = ('clamp', 'periodic')


class FlowFileError(ValueError):
    """A flow file gyre cannot use, naming the file, the variable and the reason."""


class GriddedFlow(Flow):
    name = 'gridded'
    param_names = ()

    def __init__(self, path, u: str | None = None, v: str | None = None,
                 time: str = 'clamp', cache_frames: int = 4,
                 periodic: str | None = None) -> None:
        import xarray as xr  # noqa: PLC0415
        self.path = pathlib.Path(path)
        if time not in TIME_MODES:
            raise ValueError(f'time = {time!r}: one of {TIME_MODES}')
        self.time_mode = time
        self.cache_frames = max(2, int(cache_frames))
        try:
            if self.path.suffix == '.zarr' or (self.path / '.zmetadata').exists() or \
                    (self.path / 'zarr.json').exists():
                ds = xr.open_zarr(self.path)
            else:
                ds = xr.open_dataset(self.path, cache=False)
        except FileNotFoundError:
            raise FlowFileError(f'{self.path}: no such flow file') from None
        except Exception as e:  # noqa: BLE001 - each backend raises its own
            raise FlowFileError(f'{self.path}: not a NetCDF or Zarr file '
                                f'({type(e).__name__}: {e})') from None
        self._ds = ds
        self.u_name = self._variable(ds, u, U_NAMES, 'eastward (u)')
        self.v_name = self._variable(ds, v, V_NAMES, 'northward (v)')
        self._u, self._v = ds[self.u_name], ds[self.v_name]
        self.speed_factor = self._speed_units(self._u)
        if self._speed_units(self._v) != self.speed_factor:
            raise FlowFileError(f'{self.path}: {self.u_name} and {self.v_name} have different '
                                'units')
        self.time_dim, self.y_dim, self.x_dim = self._dims(self._u)
        if self._v.dims != self._u.dims:
            raise FlowFileError(f'{self.path}: {self.v_name} has dimensions {self._v.dims}, '
                                f'{self.u_name} {self._u.dims}')
        self.xs, self.ys = self._space(ds)
        wrap = str(ds.attrs.get('gyre_periodic', '')) if periodic is None else periodic
        self.wrap_x, self.wrap_y = 'x' in wrap, 'y' in wrap
        if self.wrap_x:
            self.xs = np.append(self.xs, 2 * self.xs[-1] - self.xs[-2])
        if self.wrap_y:
            self.ys = np.append(self.ys, 2 * self.ys[-1] - self.ys[-2])
        self.ts = self._times(ds)
        self._ts_list = self.ts.tolist()
        # the frame after the last is the first (periodic time), as _time_index's ext
        self._ts_periodic = self._ts_list + (
            [float(self.ts[-1] + (self.ts[-1] - self.ts[-2]))] if len(self.ts) > 1 else [])
        self._frames: collections.OrderedDict[int, tuple[np.ndarray, np.ndarray]] = \
            collections.OrderedDict()
        self.frames_read = 0
        first_u, first_v = self._read(0)
        nan = ~(np.isfinite(first_u) & np.isfinite(first_v))
        self._open_nodes = ~nan.ravel()
        self._uniform = [self._is_uniform(self.xs), self._is_uniform(self.ys)]
        if nan.all():
            raise FlowFileError(f'{self.path}: {self.u_name} / {self.v_name} are NaN (missing) '
                                'everywhere in the first frame')
        # a cell is a wall when one of its four corners is missing
        self.wall_cells = nan[:-1, :-1] | nan[1:, :-1] | nan[:-1, 1:] | nan[1:, 1:]
        self._any_wall = bool(self.wall_cells.any())
        self._rms: float | None = None
        self._description: dict | None = None

    # ---------------------------------------------------------------- reading the file
    def _variable(self, ds, given: str | None, standard: tuple[str, ...], what: str) -> str:
        if given is not None:
            if given not in ds.data_vars:
                raise FlowFileError(f'{self.path}: no variable {given!r} (the {what} velocity '
                                    f'asked for); it has {sorted(ds.data_vars)}')
            return given
        for name, var in ds.data_vars.items():
            if var.attrs.get('standard_name') in standard:
                return str(name)
        raise FlowFileError(f'{self.path}: no {what} velocity: no variable with a standard_name '
                            f'of {list(standard[:3])}...; name it (u=..., v=...); variables: '
                            f'{sorted(ds.data_vars)}')

    def _speed_units(self, var) -> float:
        units = str(var.attrs.get('units', '')).strip()
        if units not in SPEED_UNITS:
            raise FlowFileError(f'{self.path}: {var.name} has units {units!r}, not a speed '
                                f'({sorted(SPEED_UNITS)})')
        return SPEED_UNITS[units]

    def _dims(self, var) -> tuple[str | None, str, str]:
        dims = list(var.dims)
        if len(dims) == 2:
            return None, dims[0], dims[1]
        if len(dims) == 3:
            return dims[0], dims[1], dims[2]
        raise FlowFileError(f'{self.path}: {var.name} has dimensions {tuple(dims)}; a flow is '
                            '(time, y, x) or (y, x)')

    def _coordinate(self, ds, dim: str) -> tuple[np.ndarray, str]:
        if dim not in ds.coords:
            raise FlowFileError(f'{self.path}: dimension {dim!r} has no coordinate variable')
        c = ds.coords[dim]
        values = np.asarray(c.values)
        if values.ndim != 1 or len(values) < 2:
            raise FlowFileError(f'{self.path}: coordinate {dim!r} needs at least 2 points')
        if np.issubdtype(values.dtype, np.number) and not np.all(np.isfinite(values)):
            raise FlowFileError(f'{self.path}: coordinate {dim!r} holds non-finite values')
        return values, str(c.attrs.get('units', '')).strip()

    def _space(self, ds) -> tuple[np.ndarray, np.ndarray]:
        xv, xu = self._coordinate(ds, self.x_dim)
        yv, yu = self._coordinate(ds, self.y_dim)
        for dim, vals in ((self.x_dim, xv), (self.y_dim, yv)):
            if not np.all(np.diff(vals) > 0):
                raise FlowFileError(f'{self.path}: coordinate {dim!r} is not strictly '
                                    'increasing (monotonic)')
        if xu in DEGREE_UNITS and yu in DEGREE_UNITS:  # lon / lat: a local metric frame
            lat0 = math.radians(float(yv[0]))
            xs = EARTH_RADIUS * math.cos(lat0) * np.radians(xv - xv[0])
            ys = EARTH_RADIUS * np.radians(yv - yv[0])
            self.geographic = (float(xv[0]), float(yv[0]))
            return xs, ys
        for dim, unit in ((self.x_dim, xu), (self.y_dim, yu)):
            if unit not in LENGTH_UNITS:
                raise FlowFileError(f'{self.path}: coordinate {dim!r} has units {unit!r}, not a '
                                    f'length ({sorted(LENGTH_UNITS)}) nor degrees')
        self.geographic = None
        return (xv.astype(np.float64) * LENGTH_UNITS[xu],
                yv.astype(np.float64) * LENGTH_UNITS[yu])

    def _times(self, ds) -> np.ndarray:
        if self.time_dim is None:
            return np.zeros(1)
        values, unit = self._coordinate(ds, self.time_dim)
        if np.issubdtype(values.dtype, np.datetime64):
            seconds = (values - values[0]) / np.timedelta64(1, 's')
        elif unit in ('s', 'seconds', 'second', 'sec'):
            seconds = values.astype(np.float64) - float(values[0])
        else:
            raise FlowFileError(f'{self.path}: time has units {unit!r}; seconds or a CF '
                                'datetime ("seconds since ...")')
        seconds = np.asarray(seconds, dtype=np.float64)
        if not np.all(np.diff(seconds) > 0):
            raise FlowFileError(f'{self.path}: time is not strictly increasing (monotonic)')
        return seconds

    def _read(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame i from the file: u, v as (ny, nx) float64 m/s, NaN where missing, the
        periodic row and column appended."""
        sel = {self.time_dim: i} if self.time_dim is not None else {}
        u = np.asarray(self._u.isel(sel).values, dtype=np.float64) * self.speed_factor
        v = np.asarray(self._v.isel(sel).values, dtype=np.float64) * self.speed_factor
        if self.wrap_x:
            u, v = (np.concatenate([f, f[:, :1]], axis=1) for f in (u, v))
        if self.wrap_y:
            u, v = (np.concatenate([f, f[:1]], axis=0) for f in (u, v))
        self.frames_read += 1
        return u, v

    def _frame(self, i: int) -> np.ndarray:
        """Frame i as its cells' corners: row k = iy * nx + ix holds (u, v) at the corners
        (ix, iy), (ix + 1, iy), (ix, iy + 1), (ix + 1, iy + 1) of the cell whose lower-left
        node is k (one gather per interpolation instead of eight); missing values 0 (their
        cells are walls). From the cache or the file; at most cache_frames kept."""
        got = self._frames.get(i)
        if got is not None:
            self._frames.move_to_end(i)
            return got
        u, v = (np.nan_to_num(f) for f in self._read(i))
        ny, nx = u.shape
        frame = np.zeros((ny, nx, 8))
        for j, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
            frame[:ny - dy, :nx - dx, 2 * j] = u[dy:, dx:]
            frame[:ny - dy, :nx - dx, 2 * j + 1] = v[dy:, dx:]
        frame = frame.reshape(ny * nx, 8)
        self._frames[i] = frame
        while len(self._frames) > self.cache_frames:
            self._frames.popitem(last=False)
        return frame

    @staticmethod
    def _is_uniform(c: np.ndarray) -> bool:
        d = np.diff(c)
        return bool(np.allclose(d, d[0], rtol=1e-9, atol=0.0))

    @staticmethod
    def _locate(p: np.ndarray, c: np.ndarray, uniform: bool) -> tuple[np.ndarray, np.ndarray]:
        """Cell index i and fraction f in [0, 1] of points p on coordinate c (clamped)."""
        # np.maximum / np.minimum: np.clip's Python wrapper costs more than the arithmetic
        # at the few points of an episode step
        if uniform:  # no search: the cell and the fraction from the spacing
            s = (p - c[0]) * ((len(c) - 1) / (c[-1] - c[0]))
            np.minimum(np.maximum(s, 0.0, out=s), len(c) - 1, out=s)
            i = np.minimum(s.astype(np.int64), len(c) - 2)
            return i, s - i
        pc = np.minimum(np.maximum(p, c[0]), c[-1])
        i = np.minimum(np.maximum(np.searchsorted(c, pc, 'right') - 1, 0), len(c) - 2)
        lo = c[i]
        return i, (pc - lo) / (c[i + 1] - lo)

    # ---------------------------------------------------------------- the interface
    @property
    def domain(self) -> tuple[float, float, float, float]:
        return (float(self.xs[0]), float(self.xs[-1]), float(self.ys[0]), float(self.ys[-1]))

    @property
    def characteristic_speed(self) -> float:
        """RMS speed over the open cells of up to 16 frames spread over the record."""
        if self._rms is None:
            own = (slice(None, -1 if self.wrap_y else None),
                   slice(None, -1 if self.wrap_x else None))
            shape = (len(self.ys), len(self.xs))
            keep = self._open_nodes.reshape(shape)[own]
            total, count = 0.0, 0
            for i in np.unique(np.linspace(0, len(self.ts) - 1, 16).round().astype(int)):
                f = self._frame(int(i))  # column 0, 1: (u, v) at the node itself
                s2 = (f[:, 0] ** 2 + f[:, 1] ** 2).reshape(shape)[own]
                total += float(s2[keep].sum())
                count += int(keep.sum())
            self._rms = float(np.sqrt(total / count))
        return self._rms

    def describe(self) -> dict:
        if self._description is None:
            self._description = self._describe()
        return self._description

    def _describe(self) -> dict:
        h = hashlib.sha256()
        files = [self.path] if self.path.is_file() else sorted(
            p for p in self.path.rglob('*') if p.is_file())
        for f in files:
            with open(f, 'rb') as fh:
                for block in iter(lambda: fh.read(1 << 20), b''):
                    h.update(block)
        return {'kind': self.name, 'source': self.path.name, 'u': self.u_name,
                'v': self.v_name, 'time': self.time_mode,
                'periodic': 'x' * self.wrap_x + 'y' * self.wrap_y,
                'bytes_sha256': h.hexdigest()}

    def _time_index(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(frame index i, weight w of frame i + 1) for times t."""
        ts = self.ts
        if len(ts) == 1:
            return np.zeros(t.shape, dtype=np.int64), np.zeros(t.shape)
        if self.time_mode == 'periodic':
            step = ts[-1] - ts[-2]
            period = ts[-1] - ts[0] + step
            t = ts[0] + np.mod(t - ts[0], period)
            ext = np.append(ts, ts[-1] + step)  # the frame after the last is the first
        else:
            t = np.minimum(np.maximum(t, ts[0]), ts[-1])
            ext = ts
        i = np.minimum(np.maximum(np.searchsorted(ext, t, 'right') - 1, 0), len(ext) - 2)
        w = (t - ext[i]) / (ext[i + 1] - ext[i])
        return i, w

    def _one_time_index(self, t: float) -> tuple[int, float]:
        """_time_index for one time, in Python floats (the same arithmetic in float64)."""
        ts = self._ts_list
        if len(ts) == 1:
            return 0, 0.0
        if self.time_mode == 'periodic':
            step = ts[-1] - ts[-2]
            t = ts[0] + (t - ts[0]) % (ts[-1] - ts[0] + step)
            ext = self._ts_periodic
        else:
            t = min(max(t, ts[0]), ts[-1])
            ext = ts
        i = min(max(bisect.bisect_right(ext, t) - 1, 0), len(ext) - 2)
        return i, (t - ext[i]) / (ext[i + 1] - ext[i])

    def fields(self, x, y, t, params=None) -> FlowFields:
        self.check_params(params)
        return self._interpolate(x, y, t, True)

    def velocity(self, x, y, t, params=None) -> tuple[np.ndarray, np.ndarray]:
        self.check_params(params)
        f = self._interpolate(x, y, t, False)
        return f.vx, f.vy

    def _interpolate(self, x, y, t, vorticity: bool) -> FlowFields:
        """Bilinear in space within each frame, linear between the two frames about t; the
        vorticity (when asked) is the curl dv/dx - du/dy of that interpolant."""
        x, y, t = (np.asarray(a, dtype=np.float64) for a in (x, y, t))
        if not x.shape == y.shape == t.shape:
            x, y, t = np.broadcast_arrays(x, y, t)
        shape = x.shape
        x, y, t = x.ravel(), y.ravel(), t.ravel()
        xs, ys = self.xs, self.ys
        ix, fx = self._locate(x, xs, self._uniform[0])
        iy, fy = self._locate(y, ys, self._uniform[1])
        k00 = iy * len(xs) + ix
        n = len(x)
        t0 = float(t[0]) if n else 0.0
        if n and (t[-1] == t0 and (n < 3 or (t == t0).all())):
            # every point at one time (the robots of a vector env, a planner's samples):
            # one lookup and two gathers of (n, 8) corner rows
            i, w = self._one_time_index(t0)
            c = self._frame(i)[k00]
            if len(self.ts) > 1:
                b = self._frame((i + 1) % len(self.ts))[k00]
                c += w * (b - c)
        else:
            it, wt = self._time_index(t)
            c = np.empty((n, 8))  # the cell corners' (u, v), blended in time
            for i in np.unique(it):  # robots at the same time share their two frames
                rows = np.flatnonzero(it == i)
                a = self._frame(int(i))[k00[rows]]
                if len(self.ts) > 1:
                    b = self._frame((int(i) + 1) % len(self.ts))[k00[rows]]
                    a += wt[rows][:, None] * (b - a)
                c[rows] = a
        u00, v00, u10, v10, u01, v01, u11, v11 = c.T
        gx, gy = 1.0 - fx, 1.0 - fy
        vx = gy * (gx * u00 + fx * u10) + fy * (gx * u01 + fx * u11)
        vy = gy * (gx * v00 + fx * v10) + fy * (gx * v01 + fx * v11)
        wall = self.wall_cells[iy, ix] if self._any_wall else np.zeros(n, dtype=bool)
        if self._any_wall:
            vx[wall] = vy[wall] = 0.0
        if not vorticity:
            return FlowFields(vx.reshape(shape), vy.reshape(shape), None)
        dx, dy = xs[ix + 1] - xs[ix], ys[iy + 1] - ys[iy]
        dudy = (gx * (u01 - u00) + fx * (u11 - u10)) / dy
        dvdx = (gy * (v10 - v00) + fy * (v11 - v01)) / dx
        zeta = dvdx - dudy
        if self._any_wall:
            zeta[wall] = 0.0
        return FlowFields(vx.reshape(shape), vy.reshape(shape), zeta.reshape(shape))

    def nearest_open(self, points: np.ndarray) -> np.ndarray:
        """The centre of the nearest open cell to each point (N, 2)."""
        iy, ix = np.nonzero(~self.wall_cells)
        cx = 0.5 * (self.xs[ix] + self.xs[ix + 1])
        cy = 0.5 * (self.ys[iy] + self.ys[iy + 1])
        out = np.empty_like(points)
        for k, (px, py) in enumerate(points):
            j = int(np.argmin((cx - px) ** 2 + (cy - py) ** 2))
            out[k] = cx[j], cy[j]
        return out

    def is_wall(self, x, y) -> np.ndarray:
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64),
                                   np.asarray(y, dtype=np.float64))
        ix, _ = self._locate(x, self.xs, self._uniform[0])
        iy, _ = self._locate(y, self.ys, self._uniform[1])
        return self.wall_cells[iy, ix]


def write_double_gyre(out, nx: int = 201, ny: int = 101, frames: int = 161, dt: float = 0.5,
                      A: float = 0.1, eps: float = 0.25, omega: float = 1.5) -> pathlib.Path:
    """A CF NetCDF copy of the double gyre with fixed (A, eps, omega) on an nx x ny grid over
    the domain, `frames` frames dt seconds apart (the default: 80 s): for comparing a gridded
    flow with the closed form it samples."""
    import xarray as xr  # noqa: PLC0415
    from gyre_sim import flow  # noqa: PLC0415
    g = [flow.sample_grid(k * dt, A, eps, omega, nx, ny) for k in range(frames)]
    attrs = {'units': 'm s-1'}
    ds = xr.Dataset(
        {'u': (('time', 'y', 'x'), np.stack([f.vx for f in g]),
               {**attrs, 'standard_name': 'eastward_sea_water_velocity'}),
         'v': (('time', 'y', 'x'), np.stack([f.vy for f in g]),
               {**attrs, 'standard_name': 'northward_sea_water_velocity'})},
        coords={'time': ('time', np.arange(frames) * dt, {'units': 's'}),
                'y': ('y', g[0].y[:, 0], {'units': 'm'}),
                'x': ('x', g[0].x[0], {'units': 'm'})},
        attrs={'Conventions': 'CF-1.8', 'title': f'gyre: the double gyre, A={A}, eps={eps}, '
               f'omega={omega}, sampled on a grid'})
    out = pathlib.Path(out)
    ds.to_netcdf(out)
    return out
