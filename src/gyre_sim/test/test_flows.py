"""The flow interface: the double gyre behind it bit for bit, a gridded flow from CF NetCDF
and Zarr files (interpolation, walls, time, lazy frames), and bad files refused by name."""
import numpy as np
import pytest

from gyre_sim import flow
from gyre_sim.flows import DoubleGyre, Flow, load_flow

xr = pytest.importorskip('xarray')
from gyre_sim.flows.gridded import FlowFileError, GriddedFlow, write_double_gyre  # noqa: E402


def points(n=500, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0, 2, n), rng.uniform(0, 1, n), rng.uniform(0, 80, n)


def test_the_double_gyre_is_the_closed_form_bit_for_bit():
    x, y, t = points()
    params = (np.full(500, 0.1), np.linspace(0, 0.5, 500), np.linspace(0.5, 2.0, 500))
    got = DoubleGyre().fields(x, y, t, params)
    want = flow.fields(x, y, t, *params)
    assert all(np.array_equal(a, b) for a, b in zip(got, want))
    assert load_flow('double_gyre').param_names == ('A', 'eps', 'omega')
    with pytest.raises(ValueError, match="takes parameters \\['A', 'eps', 'omega'\\]"):
        DoubleGyre().fields(x, y, t, params[:2])
    # the generic integrator of Flow.advance is the fused closed-form one, to round-off
    ux, uy = np.full(500, 0.1), np.full(500, -0.05)
    fused = DoubleGyre().advance(x, y, t, ux, uy, params, 0.1)
    generic = Flow.advance(DoubleGyre(), x, y, t, ux, uy, params, 0.1)
    assert np.allclose(fused, generic, rtol=0, atol=1e-15)


def test_episodes_in_a_flow_without_parameters(gridded_dg):
    from gyre_agent.observations import ObservationSpec
    from gyre_sim.env import DoubleGyreNavVectorEnv, NavigationCore
    from gyre_sim.episodes import get_preset
    env = DoubleGyreNavVectorEnv(4, 'velocity', flow=str(gridded_dg))
    obs, info = env.reset(seed=3)
    assert 'A' not in info and obs.shape == (4, 4) and np.isfinite(obs).all()
    assert np.isinf(env.single_observation_space.high[2:]).all()
    ref = DoubleGyreNavVectorEnv(4, 'velocity')
    ref_obs, ref_info = ref.reset(seed=3)
    assert np.array_equal(info['start'], ref_info['start'])  # the same draws, paired
    with pytest.raises(ValueError, match='read the flow.s parameters, and flow gridded:dg.nc'):
        NavigationCore(1, ObservationSpec('velocity', with_params=True, params=('eps', 'omega')),
                       get_preset('paper'), flow=str(gridded_dg))


def test_walls_stop_robots_and_starts_move_off_them(tmp_path, gridded_dg):
    ds = xr.open_dataset(gridded_dg).isel(time=slice(0, 4)).load()
    u = ds['u'].values.copy()
    u[:, :, 200:] = np.nan  # the east half is land
    ds['u'] = (ds['u'].dims, u, ds['u'].attrs)
    ds.to_netcdf(tmp_path / 'coast.nc')
    g = GriddedFlow(tmp_path / 'coast.nc')
    placed = g.place(np.array([[1.5, 0.5], [0.5, 0.5]]))
    assert not g.is_wall(placed[:, 0], placed[:, 1]).any() and placed[0, 0] < 1.0
    assert np.array_equal(placed[1], [0.5, 0.5])
    x, y = np.array([0.99]), np.array([0.5])
    nx, ny = g.advance(x, y, 0.0, np.array([0.2]), np.array([0.0]), None, 0.5)
    assert (nx[0], ny[0]) == (0.99, 0.5)  # the step would end on land: it stays


@pytest.fixture(scope='module')
def gridded_dg(tmp_path_factory):
    return write_double_gyre(tmp_path_factory.mktemp('dg') / 'dg.nc', nx=401, ny=201,
                             frames=161, dt=0.5, A=0.1, eps=0.25, omega=1.5)


@pytest.mark.parametrize('time', ['clamp', 'periodic'])
def test_points_at_one_time_take_the_general_paths_values(gridded_dg, time):
    """The fast path for points sharing one time (every env step) gives, bit for bit, what
    the per-point time lookup gives for the same points."""
    g = GriddedFlow(gridded_dg, time=time)
    x, y, _ = points(300, seed=4)
    for t0 in (-3.0, 0.0, 17.25, 40.5, 79.9, 80.0, 123.4):
        one = g.fields(x, y, np.full(300, t0))
        # one point at another time sends the same points through the general path
        mixed = g.fields(np.append(x, 1.0), np.append(y, 0.5), np.append(np.full(300, t0), 1.0))
        for a, b in zip(one, mixed):
            assert np.array_equal(a, b[:300])


def test_a_gridded_double_gyre_is_within_its_interpolation_bound(gridded_dg):
    g = GriddedFlow(gridded_dg)
    x, y, t = points(2000, seed=1)
    got = g.fields(x, y, t)
    want = flow.fields(x, y, t, 0.1, 0.25, 1.5)
    err = np.hypot(got.vx - want.vx, got.vy - want.vy)
    # bilinear in space (h = 0.005 m: ~1e-5 m/s) and linear in time (0.5 s frames: the
    # error of the oscillation a = eps sin(omega t), ~ eps omega^2 dt^2 / 8 in a) dominate
    assert err.max() < 0.02 and np.sqrt(np.mean(err ** 2)) < 0.006, (err.max(), err.std())
    assert g.domain == (0.0, 2.0, 0.0, 1.0) and not g.is_wall(x, y).any()
    # the vorticity is the curl of the interpolated velocity (not a separate estimate)
    h = 1e-6
    dvdx = (g.fields(x + h, y, t).vy - g.fields(x - h, y, t).vy) / (2 * h)
    dudy = (g.fields(x, y + h, t).vx - g.fields(x, y - h, t).vx) / (2 * h)
    inside = (x > 0.01) & (x < 1.99) & (y > 0.01) & (y < 0.99)
    # away from cell edges, where the interpolant's derivative jumps (cells 0.005 m wide)
    fx, fy = np.mod(x / 0.005, 1.0), np.mod(y / 0.005, 1.0)
    within = inside & (np.minimum(fx, 1 - fx) > 1e-3) & (np.minimum(fy, 1 - fy) > 1e-3)
    assert within.sum() > 1900
    assert np.allclose(got.vorticity[within], (dvdx - dudy)[within], atol=1e-6)
    # the velocity's time-interpolation error times the wavenumber pi (|zeta| up to ~3)
    assert np.max(np.abs(got.vorticity - want.vorticity)[inside]) < 0.2


def test_walls_time_modes_lazy_frames_and_zarr(tmp_path, gridded_dg):
    ds = xr.open_dataset(gridded_dg).load()
    u = ds['u'].values.copy()
    u[:, 50:60, 100:120] = np.nan  # an island
    ds['u'] = (ds['u'].dims, u, ds['u'].attrs)
    ds.to_netcdf(tmp_path / 'island.nc')
    g = GriddedFlow(tmp_path / 'island.nc', time='periodic', cache_frames=3)
    assert g.is_wall(np.array([0.55]), np.array([0.27]))[0]
    f = g.fields(np.array([0.55]), np.array([0.27]), np.array([3.0]))
    assert f.vx[0] == 0 and f.vy[0] == 0
    # periodic: the frame after the last is the first; clamp holds the last
    period = 161 * 0.5
    a = g.fields(np.array([1.3]), np.array([0.6]), np.array([2.0]))
    b = g.fields(np.array([1.3]), np.array([0.6]), np.array([2.0 + period]))
    assert np.allclose(a.vx, b.vx)
    clamp = GriddedFlow(gridded_dg)
    assert np.allclose(clamp.fields(np.array([1.3]), np.array([0.6]), np.array([1e6])).vx,
                       clamp.fields(np.array([1.3]), np.array([0.6]), np.array([80.0])).vx)
    for k in range(100):  # sweeping through time keeps at most cache_frames frames
        g.fields(np.array([1.0]), np.array([0.5]), np.array([k * 0.8]))
    assert len(g._frames) <= 3 and g.frames_read > 100
    ds.to_zarr(tmp_path / 'dg.zarr')
    z = GriddedFlow(tmp_path / 'dg.zarr')
    x, y, t = points(50, seed=2)
    from_zarr, from_netcdf = z.fields(x, y, t), clamp.fields(x, y, t)
    assert np.array_equal(from_zarr.vx, from_netcdf.vx)
    assert np.array_equal(from_zarr.vy, from_netcdf.vy)
    assert z.content_hash != clamp.content_hash and len(z.content_hash) == 16


def test_lat_lon_coordinates_become_a_local_metric_frame(tmp_path):
    lon = np.linspace(10.0, 10.1, 11)
    lat = np.linspace(45.0, 45.05, 6)
    ds = xr.Dataset({'uo': (('time', 'lat', 'lon'), np.ones((2, 6, 11)),
                            {'units': 'm s-1', 'standard_name': 'eastward_sea_water_velocity'}),
                     'vo': (('time', 'lat', 'lon'), np.zeros((2, 6, 11)),
                            {'units': 'm s-1', 'standard_name':
                             'northward_sea_water_velocity'})},
                    coords={'time': ('time', np.array(['2026-01-01T00', '2026-01-01T01'],
                                                      dtype='datetime64[ns]')),
                            'lat': ('lat', lat, {'units': 'degrees_north'}),
                            'lon': ('lon', lon, {'units': 'degrees_east'})})
    ds.to_netcdf(tmp_path / 'geo.nc')
    g = GriddedFlow(tmp_path / 'geo.nc')
    x0, x1, y0, y1 = g.domain
    assert abs(x1 - 6_371_000 * np.cos(np.radians(45)) * np.radians(0.1)) < 1.0
    assert abs(y1 - 6_371_000 * np.radians(0.05)) < 1.0 and g.ts[-1] == 3600.0


@pytest.mark.parametrize('damage, said', [
    (lambda ds: ds.drop_vars('v'), 'no northward (v) velocity'),
    (lambda ds: ds.assign(u=ds['u'].assign_attrs(units='furlongs')), "u has units 'furlongs'"),
    (lambda ds: ds.isel(x=slice(None, None, -1)), "coordinate 'x' is not strictly increasing"),
    (lambda ds: ds.assign_coords(time=('time', ds['time'].values[::-1], {'units': 's'})),
     'time is not strictly increasing'),
    (lambda ds: ds.assign(u=ds['u'] * np.nan), 'NaN (missing) everywhere'),
    (lambda ds: ds.assign_coords(x=('x', ds['x'].values, {'units': 'parsecs'})),
     "coordinate 'x' has units 'parsecs'"),
])
def test_bad_files_are_refused_naming_the_variable(tmp_path, gridded_dg, damage, said):
    ds = xr.open_dataset(gridded_dg).isel(time=slice(0, 3)).load()
    damage(ds).to_netcdf(tmp_path / 'bad.nc')
    with pytest.raises(FlowFileError, match=said.replace('(', '\\(').replace(')', '\\)')):
        GriddedFlow(tmp_path / 'bad.nc')
    with pytest.raises(FlowFileError, match='no such flow file'):
        GriddedFlow(tmp_path / 'nope.nc')



def test_the_viz_draws_the_flow_an_episode_names(gridded_dg):
    import rerun as rr
    from gyre_agent.contract.episode import EpisodeInfo
    from gyre_sim import viz
    g = GriddedFlow(gridded_dg)
    info = EpisodeInfo(0, 0, 100_000_000, 800, (0.5, 0.5), (1.5, 0.5), (), 'paper',
                       0, flow=g.flow_id, flow_hash=g.content_hash)
    rec = rr.RecordingStream('gyre_test_flows')
    rec.memory_recording()
    scene = viz.EpisodeScene(rec, info, '', viz.VizConfig(flow=str(gridded_dg)))
    x, y = np.array([0.3, 1.2]), np.array([0.4, 0.7])
    assert np.array_equal(scene.velocity(x, y, 3.0)[0], g.velocity(x, y, 3.0)[0])
    assert scene.limit > 1.0  # the double gyre's |zeta| reaches ~3
    other = EpisodeInfo(**{**info.__dict__, 'flow_hash': '0' * 16})
    assert viz.EpisodeScene(rec, other, '', viz.VizConfig(flow=str(gridded_dg))).flow is None
    assert viz.EpisodeScene(rec, info).flow is None  # the viz was not given the file
    scene.advance(0)
    scene.flush()
