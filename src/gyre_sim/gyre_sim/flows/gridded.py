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
        self._frames: collections.OrderedDict[int, tuple[np.ndarray, np.ndarray]] = \
            collections.OrderedDict()
        self.frames_read = 0
        first_u, first_v = self._frame(0)
        nan = ~(np.isfinite(first_u) & np.isfinite(first_v))
        if nan.all():
            raise FlowFileError(f'{self.path}: {self.u_name} / {self.v_name} are NaN (missing) '
                                'everywhere in the first frame')
        # a cell is a wall when one of its four corners is missing
        self.wall_cells = nan[:-1, :-1] | nan[1:, :-1] | nan[:-1, 1:] | nan[1:, 1:]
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

    def _frame(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame i (u, v as (ny, nx) float64 m/s, NaN where missing), from the cache or read
        from the file; at most cache_frames kept."""
        got = self._frames.get(i)
        if got is not None:
            self._frames.move_to_end(i)
            return got
        sel = {self.time_dim: i} if self.time_dim is not None else {}
        u = np.asarray(self._u.isel(sel).values, dtype=np.float64) * self.speed_factor
        v = np.asarray(self._v.isel(sel).values, dtype=np.float64) * self.speed_factor
        if self.wrap_x:
            u, v = (np.concatenate([f, f[:, :1]], axis=1) for f in (u, v))
        if self.wrap_y:
            u, v = (np.concatenate([f, f[:1]], axis=0) for f in (u, v))
        self.frames_read += 1
        self._frames[i] = (u, v)
        while len(self._frames) > self.cache_frames:
            self._frames.popitem(last=False)
        return u, v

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
            total, count = 0.0, 0
            for i in np.unique(np.linspace(0, len(self.ts) - 1, 16).round().astype(int)):
                u, v = self._frame(int(i))
                s2 = (u[own] ** 2 + v[own] ** 2)
                total += float(np.nansum(s2))
                count += int(np.isfinite(s2).sum())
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
            t = np.clip(t, ts[0], ts[-1])
            ext = ts
        i = np.clip(np.searchsorted(ext, t, 'right') - 1, 0, len(ext) - 2)
        w = (t - ext[i]) / (ext[i + 1] - ext[i])
        return i, w

    def fields(self, x, y, t, params=None) -> FlowFields:
        self.check_params(params)
        x, y, t = np.broadcast_arrays(np.asarray(x, dtype=np.float64),
                                      np.asarray(y, dtype=np.float64),
                                      np.asarray(t, dtype=np.float64))
        shape = x.shape
        x, y, t = x.ravel(), y.ravel(), t.ravel()
        xs, ys = self.xs, self.ys
        xc, yc = np.clip(x, xs[0], xs[-1]), np.clip(y, ys[0], ys[-1])
        ix = np.clip(np.searchsorted(xs, xc, 'right') - 1, 0, len(xs) - 2)
        iy = np.clip(np.searchsorted(ys, yc, 'right') - 1, 0, len(ys) - 2)
        dx, dy = xs[ix + 1] - xs[ix], ys[iy + 1] - ys[iy]
        fx, fy = (xc - xs[ix]) / dx, (yc - ys[iy]) / dy
        it, wt = self._time_index(t)
        vx, vy, zeta = np.zeros(len(x)), np.zeros(len(x)), np.zeros(len(x))
        for i in np.unique(it):  # robots at the same time share their two frames
            rows = np.flatnonzero(it == i)
            nxt = (i + 1) % len(self.ts) if len(self.ts) > 1 else i
            for frame, weight in ((i, 1.0 - wt[rows]), (nxt, wt[rows])):
                u, v = self._frame(int(frame))
                a, b, z = self._bilinear(u, v, ix[rows], iy[rows], fx[rows], fy[rows],
                                         dx[rows], dy[rows])
                vx[rows] += weight * a
                vy[rows] += weight * b
                zeta[rows] += weight * z
        wall = self.wall_cells[iy, ix]
        vx[wall] = vy[wall] = zeta[wall] = 0.0
        return FlowFields(vx.reshape(shape), vy.reshape(shape), zeta.reshape(shape))

    @staticmethod
    def _bilinear(u, v, ix, iy, fx, fy, dx, dy):
        """The bilinear interpolant of u and v in cells (iy, ix) at fractions (fx, fy), and
        its curl dv/dx - du/dy (missing corners as 0: their cells are walls anyway)."""
        def corners(f):
            f = np.nan_to_num(f)
            return f[iy, ix], f[iy, ix + 1], f[iy + 1, ix], f[iy + 1, ix + 1]
        u00, u10, u01, u11 = corners(u)
        v00, v10, v01, v11 = corners(v)
        gx, gy = 1.0 - fx, 1.0 - fy
        ui = gx * gy * u00 + fx * gy * u10 + gx * fy * u01 + fx * fy * u11
        vi = gx * gy * v00 + fx * gy * v10 + gx * fy * v01 + fx * fy * v11
        dudy = (gx * (u01 - u00) + fx * (u11 - u10)) / dy
        dvdx = (gy * (v10 - v00) + fy * (v11 - v01)) / dx
        return ui, vi, dvdx - dudy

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
        xs, ys = self.xs, self.ys
        ix = np.clip(np.searchsorted(xs, np.clip(x, xs[0], xs[-1]), 'right') - 1, 0,
                     len(xs) - 2)
        iy = np.clip(np.searchsorted(ys, np.clip(y, ys[0], ys[-1]), 'right') - 1, 0,
                     len(ys) - 2)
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
