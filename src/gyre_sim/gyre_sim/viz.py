"""Rerun views of navigation episodes (pure: no rclpy). One implementation for viz_node, bag
replay (`gyre viz`), evaluations (`gyre eval --rerun`) and the demo.

Entity layout, one subtree per episode (and per robot namespace):

  {ns}/episode_NNNN/map                  map frame (x right, y up; the 2D view is y down)
  {ns}/episode_NNNN/map/field            vorticity image of the current flow, refreshed
  {ns}/episode_NNNN/map/flow             flow arrows on a coarse grid
  {ns}/episode_NNNN/map/start, goal      markers; goal/radius is the target circle (delta)
  {ns}/episode_NNNN/map/{track}/position current position (one row per step)
  {ns}/episode_NNNN/map/{track}/trajectory  path so far, segments coloured by time
  {ns}/episode_NNNN/map/{track}/command, flow_here   arrows at the robot
  {ns}/episode_NNNN/metrics/{track}/...  distance, control_effort, cumulative_reward, hits
  {ns}/episode_NNNN/legend               colour scale of the field (text + colour bar)

A track is one robot (`robot` for the ROS stack and bags) or one policy (evaluations). All
data is logged on the `sim_time` timeline (a duration): the ROS stamp where there is one,
else the episode time k dt.
"""
from __future__ import annotations

import dataclasses
import functools
import os
import time
from typing import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from gyre_agent.contract.assembler import Step
from gyre_agent.contract.episode import EpisodeInfo
from gyre_agent.contract.constants import DOMAIN_X, DOMAIN_Y
from gyre_sim.flows import FLOWS, Flow, load_flow
from gyre_sim.render import colourise, vorticity_limit
from gyre_sim.reward import ALPHA, DELTA, reward_terms

SIM_TIME = 'sim_time'
SINKS = ('auto', 'save', 'spawn', 'connect', 'serve')
BLUEPRINT_WHEN = ('episode', 'finish', 'none')
TRACK_COLOURS = [(255, 221, 0), (0, 230, 118), (255, 64, 129), (64, 196, 255), (255, 145, 0),
                 (179, 136, 255)]


@dataclasses.dataclass(frozen=True)
class VizConfig:
    field_nx: int = 120
    """Columns of the field image (rows: half as many, the domain's aspect ratio)."""
    field_period: float = 0.5
    """Seconds of simulation time between refreshes of the field image and flow arrows."""
    arrows_nx: int = 20
    """Flow arrows per row of the coarse grid (half as many rows)."""
    flush_every: int = 400
    """Most steps buffered before they are sent (and the trajectory strip is re-logged)."""
    flush_seconds: float = 0.5
    """Wall seconds after which buffered steps are sent anyway: a live view lags at most
    this much, and a fast lockstep loop is sent in few large batches (a flush costs a few
    milliseconds whatever its size)."""
    arrow_seconds: float = 1.0
    """Arrows show a velocity as the distance it covers in this many seconds."""
    blueprint_tabs: int = 10
    """Most recent episodes with a tab in the blueprint (older ones stay in the recording's
    entity tree): the blueprint is re-sent at every episode start and its cost grows with
    the tabs, which a long live run would pay per episode."""
    field_max_hz: float = 0.0
    """Live views: most field refreshes per wall second (0: no cap). A lockstep loop runs
    the simulation 30-50x faster than real time, so field_period alone would redraw the
    field 60-100 times per second, more than a viewer shows and most of the live logger's
    CPU; the cap skips refreshes that come too soon (the first of an episode never)."""

    flow: str = 'double_gyre'
    """The flow file of episodes in a flow other than the double gyre (their messages name
    it by id and hash): without it their field is not drawn."""

    def __post_init__(self) -> None:
        for name in ('field_nx', 'arrows_nx', 'flush_every', 'blueprint_tabs'):
            if getattr(self, name) < 2 - (name in ('flush_every', 'blueprint_tabs')):
                raise ValueError(f'VizConfig.{name} = {getattr(self, name)} is too small')
        for name in ('field_period', 'arrow_seconds', 'flush_seconds'):
            if not getattr(self, name) > 0:
                raise ValueError(f'VizConfig.{name} = {getattr(self, name)} must be positive')
        if not self.field_max_hz >= 0:
            raise ValueError(f'VizConfig.field_max_hz = {self.field_max_hz} must be >= 0')


def disable_analytics() -> None:
    """Tests, scripts and nodes never send rerun usage data (TELEMETRY_ENABLED is the SDK's
    switch; the viewer's own analytics stay off in a spawned viewer on CI)."""
    os.environ.setdefault('TELEMETRY_ENABLED', 'false')
    os.environ.setdefault('RERUN_TELEMETRY_ENABLED', 'false')


def resolve_sink(sink: str) -> str:
    """auto -> spawn where there is a display, else save; the others as they are."""
    if sink not in SINKS:
        raise ValueError(f'rerun sink {sink!r} is not one of {SINKS}')
    if sink == 'auto':
        has_display = bool(os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY'))
        return 'spawn' if has_display else 'save'
    return sink


def open_recording(application_id: str, sink: str = 'auto', target: str = '',
                   recording_id: str | None = None, bind: str = '127.0.0.1',
                   web_viewer: bool = False) -> rr.RecordingStream:
    """A recording stream with its sink: save (target = .rrd path), spawn a viewer, connect
    to a running one (target = grpc url, '' for the default), serve (target = gRPC port, ''
    for the default 9876: the data on the interface `bind`, loopback unless widened, and
    with web_viewer the viewer app on http://localhost:9090, which rerun's asset server
    offers on every interface; it holds no data), or auto (spawn where there is a display,
    else save to target)."""
    disable_analytics()
    sink = resolve_sink(sink)
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    if sink == 'save':
        if not target:
            raise ValueError('rerun sink save needs a target .rrd path')
        path = os.path.abspath(target)
        if not os.path.isdir(os.path.dirname(path)):
            raise ValueError(f'rerun output {target}: directory {os.path.dirname(path)} '
                             'does not exist')
        rec.save(path)
    elif sink == 'spawn':
        rec.spawn()
    elif sink == 'connect':
        rec.connect_grpc(target or None)
    else:  # serve: a gRPC server of the data on `bind`, and the web viewer app
        server = rr.GrpcServerSink(bind_ip=bind, port=int(target) if target else 9876)
        rec.set_sinks(server)
        url = server.uri
        if web_viewer:
            # rerun's web server takes no bind address: it listens on 0.0.0.0 (the viewer
            # app only; the data is on `bind`)
            rr.serve_web_viewer(connect_to=url, open_browser=False)
            print('rerun: the web viewer app listens on every interface (0.0.0.0:9090; '
                  'rerun offers no bind address for it)', flush=True)
        print(f'rerun: data served on {bind} ({url})'
              + (', web viewer on http://localhost:9090' if web_viewer else ''), flush=True)
    return rec


def episode_root(index: int, namespace: str = '') -> str:
    ns = namespace.strip('/')
    return f'{ns}/episode_{index:04d}' if ns else f'episode_{index:04d}'


def _time(rec: rr.RecordingStream, ns: int) -> None:
    rec.set_time(SIM_TIME, duration=np.timedelta64(int(ns), 'ns'))


def _circle(centre, radius, n: int = 48) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n + 1)
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], 1)


@functools.lru_cache(maxsize=8)
def time_colours(n: int) -> np.ndarray:
    """n RGB colours from dark to bright along the episode (viridis; read-only, shared)."""
    from matplotlib import colormaps  # noqa: PLC0415
    colours = (colormaps['viridis'](np.linspace(0, 1, max(n, 1)))[:, :3] * 255).astype(np.uint8)
    colours.flags.writeable = False
    return colours


@functools.lru_cache(maxsize=4)
def _loaded(spec: str) -> Flow:
    return load_flow(spec)


def flow_of(info: EpisodeInfo, config: 'VizConfig') -> Flow | None:
    """The flow an episode ran in: a flow in closed form (the double gyre, a registered one)
    by the id the episode message names, or the configured file when its content hash is
    the one the message names; None (nothing drawn) otherwise."""
    for cls in FLOWS.values():
        flow = cls()
        if flow.flow_id == info.flow:
            return flow
    if config.flow in FLOWS:
        return None
    flow = _loaded(config.flow)
    return flow if flow.content_hash == info.flow_hash else None


class EpisodeScene:
    """The background of one episode: the field (refreshed), flow arrows, start, goal. In a
    flow other than the double gyre the field is that flow's (VizConfig.flow, its hash
    checked), or not drawn when the viz does not have it."""

    def __init__(self, rec: rr.RecordingStream, info: EpisodeInfo, namespace: str = '',
                 config: VizConfig = VizConfig(), time_offset_ns: int | None = None) -> None:
        self.rec, self.info, self.cfg = rec, info, config
        self.root = episode_root(info.index, namespace)
        self.map = f'{self.root}/map'
        self.offset_ns = info.start_ns if time_offset_ns is None else time_offset_ns
        self.next_field_t = 0.0
        self._refreshed_at = -np.inf
        self._due: list[int] = []  # steps whose refresh is not drawn yet
        self.flow = flow_of(info, config)
        self.params = info.param_values if info.has_params else None
        self.limit = 1.0 if self.flow is None else vorticity_limit(
            self.flow, self.params, info.horizon * info.dt)
        nx = config.field_nx
        ny = max(nx * int(DOMAIN_Y) // int(DOMAIN_X), 2)
        self.shape = (ny, nx)
        # pixel centres of the field image (row 0 at y = 0)
        self._gx, self._gy = np.meshgrid((np.arange(nx) + 0.5) * DOMAIN_X / nx,
                                         (np.arange(ny) + 0.5) * DOMAIN_Y / ny)
        # flow arrows from the same samples, on a coarse interior subgrid (none on the walls)
        step = max(nx // config.arrows_nx, 1)
        self._arrow_cells = (slice(step // 2, None, step), slice(step // 2, None, step))
        self._arrow_origins = np.stack([self._gx[self._arrow_cells].ravel(),
                                        self._gy[self._arrow_cells].ravel()], 1)
        rec.log(self.map, rr.Transform3D(translation=[0.0, DOMAIN_Y, 0.0],
                                         mat3x3=[[1, 0, 0], [0, -1, 0], [0, 0, 1]]), static=True)
        # Pixel (c, r) -> map (c dx, r dy): row 0 of the image is y = 0 (flipped by the map).
        rec.log(f'{self.map}/field', rr.Transform3D(scale=[DOMAIN_X / nx, DOMAIN_Y / ny, 1.0]),
                static=True)
        rec.log(f'{self.map}/flow', rr.Arrows2D.from_fields(colors=[(60, 60, 60)], radii=0.003),
                static=True)
        rec.log(f'{self.map}/start', rr.Points2D([info.start], radii=0.015,
                                                 colors=[(255, 255, 255)], labels=['start']),
                static=True)
        rec.log(f'{self.map}/goal', rr.Points2D([info.goal], radii=0.015, colors=[(0, 0, 0)],
                                                labels=['goal']), static=True)
        rec.log(f'{self.map}/goal/radius', rr.LineStrips2D([_circle(info.goal, DELTA)],
                                                           colors=[(0, 0, 0)], radii=0.004),
                static=True)
        bar = colourise(np.linspace(-self.limit, self.limit, 256)[None].repeat(12, 0),
                        self.limit)
        rec.log(f'{self.root}/legend/colour_bar', rr.Image(bar), static=True)
        what = info.describe_params() if info.has_params else \
            f'flow {info.flow} ({info.flow_hash})' + (
                '' if self.flow is not None else ': not drawn (give the viz its file: flow)')
        rec.log(f'{self.root}/legend', rr.TextDocument(
            f'**Episode {info.index}** ({info.preset}, seed {info.seed})\n\n'
            f'{what}\n\n'
            f'Field: vorticity, colour bar from {-self.limit:.3f} 1/s (blue, clockwise) '
            f'to {self.limit:.3f} 1/s (red, counter-clockwise); white = 0.\n\n'
            f'Arrows: velocity x {config.arrow_seconds:g} s. Goal circle: radius {DELTA} m.',
            media_type='text/markdown'), static=True)

    def velocity(self, x, y, t) -> tuple[np.ndarray, np.ndarray]:
        """The flow's velocity (zero where the viz does not have the flow)."""
        if self.flow is None:
            return np.zeros(np.shape(x)), np.zeros(np.shape(x))
        return self.flow.velocity(x, y, t, self.params)

    def sim_times(self, ks) -> np.ndarray:
        """The sim_time of steps ks: the episode's time offset + k dt (timedelta64[ns])."""
        return (self.offset_ns + np.asarray(ks, dtype=np.int64) * self.info.dt_ns) \
            .astype('timedelta64[ns]')

    def advance(self, k: int) -> None:
        """Refresh the background for step k when its period is due. The refresh is drawn
        at the next flush(), with every other one due by then, in one batch."""
        t = k * self.info.dt  # episode time as the simulator computes it
        if t + 1e-9 < self.next_field_t:
            return
        now = time.monotonic()
        if self.cfg.field_max_hz and self.next_field_t > 0 and \
                now - self._refreshed_at < 1.0 / self.cfg.field_max_hz:
            return  # too soon in wall time: a later step refreshes
        self._refreshed_at = now
        self.next_field_t = t + self.cfg.field_period
        self._due.append(k)

    def flush(self) -> None:
        """Draw the refreshes due since the last flush: their fields computed for all times
        at once and sent as one column per entity (one rerun call per flush, not one per
        refresh)."""
        if not self._due:
            return
        ks, self._due = np.array(self._due), []
        if self.flow is None:
            return
        info, (ny, nx), n = self.info, self.shape, len(ks)
        t = (ks * info.dt)[:, None, None]
        ff = self.flow.fields(self._gx[None], self._gy[None], t, self.params)
        times = [rr.TimeColumn(SIM_TIME, duration=self.sim_times(ks))]
        fmt = rr.components.ImageFormat(width=nx, height=ny, color_model='RGB',
                                        channel_datatype='U8')
        images = colourise(ff.vorticity, self.limit).reshape(n, -1)
        self.rec.send_columns(f'{self.map}/field', times,
                              rr.Image.columns(buffer=images, format=[fmt] * n))
        cells, origins = (slice(None), *self._arrow_cells), self._arrow_origins
        vectors = np.stack([ff.vx[cells].reshape(n, -1), ff.vy[cells].reshape(n, -1)], 2)
        self.rec.send_columns(f'{self.map}/flow', times, rr.Arrows2D.columns(
            vectors=vectors.reshape(-1, 2) * self.cfg.arrow_seconds,
            origins=np.tile(origins, (n, 1))).partition([len(origins)] * n))


class Track:
    """One robot's (or one policy's) path through an episode.

    Rows are buffered and sent as columns every `flush_every` steps (one send per entity
    instead of one log call per step: the live node keeps up with the lockstep loop).
    """

    def __init__(self, scene: EpisodeScene, name: str = 'robot', colour=None,
                 info: EpisodeInfo | None = None) -> None:
        """info: this robot's episode record where it is not the scene's (a fleet's robots
        share one scene, each with its own start and goal, drawn with its path)."""
        self.scene, self.rec, self.name = scene, scene.rec, name
        self.path = f'{scene.map}/{name}'
        self.metrics = f'{scene.root}/metrics/{name}'
        self.colour = tuple(colour or TRACK_COLOURS[0])
        goal = (info or scene.info).goal
        self.goal = np.asarray(goal, dtype=np.float64)
        if info is not None and (info.start, info.goal) != (scene.info.start, scene.info.goal):
            self.rec.log(f'{self.path}/start', rr.Points2D(
                [info.start], radii=0.012, colors=[(255, 255, 255)], labels=[f'{name} start']),
                static=True)
            self.rec.log(f'{self.path}/goal', rr.LineStrips2D(
                [_circle(goal, DELTA)], colors=[self.colour], radii=0.004), static=True)
        self.horizon = scene.info.horizon
        self.positions: list[np.ndarray] = []
        self.ks: list[int] = []
        self._row: dict[int, int] = {}  # step -> row
        self.commands: dict[int, np.ndarray] = {}
        self._ground: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # k -> (x_k, ground v)
        self.flows: dict[int, np.ndarray] = {}
        self.cumulative_reward = 0.0
        self.hits = 0
        self._scored = 0  # rows whose cumulative reward is known and sent
        self._sent = 0  # rows of positions already sent
        self._flushed_at = time.monotonic()
        self._sent_commands: set[int] = set()
        self._colours = time_colours(self.horizon)
        # Styles are static; the arrows' origins and vectors are sent per step.
        self.rec.log(f'{self.path}/command', rr.Arrows2D.from_fields(colors=[self.colour],
                                                                     radii=0.005), static=True)
        self.rec.log(f'{self.path}/flow_here', rr.Arrows2D.from_fields(colors=[(30, 30, 30)],
                                                                       radii=0.004), static=True)
        for metric in ('distance', 'control_effort', 'cumulative_reward', 'hits'):
            self.rec.log(f'{self.metrics}/{metric}', rr.SeriesLines(colors=[self.colour],
                                                                   names=[f'{name} {metric}']),
                         static=True)

    def command(self, k: int, u: np.ndarray) -> None:
        """The command applied at step k (m/s, after saturation)."""
        self.commands[k] = np.asarray(u, dtype=np.float64).reshape(2)

    def step(self, k: int, position: np.ndarray, flow: np.ndarray | None = None,
             ground_velocity: np.ndarray | None = None) -> None:
        """Step k's reading: the position, and the sensed local flow if there is one (else
        the arrow shows the flow model's value at the robot). ground_velocity, odom's
        twist.linear = flow at the robot + the command held over the step before, gives that
        command: u_{k-1} = ground_velocity - v(x_k, t_k) (no cmd_vel subscription needed)."""
        self.extend([k], np.asarray(position, dtype=np.float64).reshape(1, 2),
                    None if flow is None else np.asarray(flow, dtype=np.float64).reshape(1, 2),
                    None if ground_velocity is None else
                    np.asarray(ground_velocity, dtype=np.float64).reshape(1, 2))

    def extend(self, ks, positions: np.ndarray, flows: np.ndarray | None = None,
               ground_velocities: np.ndarray | None = None) -> None:
        """step() for several consecutive readings at once (ks ascending; rows (n, 2))."""
        ks = [int(k) for k in ks]
        prev = self.ks[-1] if self.ks else None
        row = len(self.positions)
        for i, k in enumerate(ks):
            if ground_velocities is not None and k > 0 and prev == k - 1:
                # the command is derived at the next flush, for all buffered rows at once
                self._ground[k] = (positions[i], ground_velocities[i])
            if flows is not None:
                self.flows[k] = flows[i]
            self._row[k] = row + i
            prev = k
        self.positions.extend(positions)
        self.ks.extend(ks)
        advance = self.scene.advance
        for k in ks:
            advance(k)
        cfg = self.scene.cfg
        if len(self.positions) - self._sent >= cfg.flush_every or ks[-1] >= self.horizon or \
                time.monotonic() - self._flushed_at >= cfg.flush_seconds:
            self.flush()

    def _derive_commands(self) -> None:
        """u_{k-1} = ground velocity at k - v(x_k, t_k), for the rows with no command given."""
        ks = [k for k in self._ground if (k - 1) not in self.commands]
        if ks:
            info = self.scene.info
            pos = np.array([self._ground[k][0] for k in ks])
            vx, vy = self.scene.velocity(pos[:, 0], pos[:, 1], np.array(ks) * info.dt)
            for i, k in enumerate(ks):
                self.commands[k - 1] = self._ground[k][1] - np.array([vx[i], vy[i]])
        self._ground.clear()

    def flush(self) -> None:
        """Send the buffered rows, the background refreshes due, and the path so far."""
        self.scene.flush()
        self._derive_commands()
        rec, lo = self.rec, self._sent
        self._flushed_at = time.monotonic()
        ks = self.ks[lo:]
        if ks:
            pos = np.array(self.positions[lo:])
            t = [rr.TimeColumn(SIM_TIME, duration=self.scene.sim_times(ks))]
            rec.send_columns(f'{self.path}/position', t, rr.Points2D.columns(
                positions=pos, radii=[0.012] * len(ks), colors=[self.colour] * len(ks)))
            rec.send_columns(f'{self.metrics}/distance', t, rr.Scalars.columns(
                scalars=np.linalg.norm(pos - self.goal, axis=1)))
            # The local flow: the reading where one was given, else the flow model's value
            # at the robot (what a noise-free sensor reads), for all rows at once.
            info = self.scene.info
            vel = self.scene.velocity(pos[:, 0], pos[:, 1], np.array(ks) * info.dt)
            vec = np.stack(vel, 1)
            for i, k in enumerate(ks):
                if k in self.flows:
                    vec[i] = self.flows.pop(k)
            rec.send_columns(f'{self.path}/flow_here', t, rr.Arrows2D.columns(
                origins=pos, vectors=vec * self.scene.cfg.arrow_seconds))
            self._sent = len(self.positions)
        # Commands of rows already sent. A command follows its reading, but over DDS it can
        # arrive after the next readings (different topics): take every one still pending.
        ck = sorted(k for k in self.commands if k not in self._sent_commands and k in self._row)
        if ck:
            origins = np.array([self.positions[self._row[k]] for k in ck])
            u = np.array([self.commands[k] for k in ck])
            tc = [rr.TimeColumn(SIM_TIME, duration=self.scene.sim_times(ck))]
            rec.send_columns(f'{self.path}/command', tc, rr.Arrows2D.columns(
                origins=origins, vectors=u * self.scene.cfg.arrow_seconds))
            rec.send_columns(f'{self.metrics}/control_effort', tc,
                             rr.Scalars.columns(scalars=ALPHA * (u * u).sum(1)))
            self._sent_commands.update(ck)
        self._send_rewards()
        self.log_trajectory()

    def _send_rewards(self) -> None:
        """Cumulative reward and hits of the rows whose previous command is known (the
        reward of step k needs the position k + 1 and the command k; one implementation),
        for all such rows in one reward_terms call."""
        lo, n = self._scored, len(self.ks)
        hi = max(lo, 1) if n else lo  # row 0 has no reward: it is scored at once
        while hi < n:
            prev = self.ks[hi - 1]
            if prev != self.ks[hi] - 1 or prev not in self.commands:
                break  # a missing step, or its command has not arrived (yet)
            hi += 1
        if hi == lo:
            return
        first = max(lo, 1)  # rows [first, hi) earn a reward
        rewards = np.full(hi - lo, self.cumulative_reward)
        hits = np.full(hi - lo, float(self.hits))
        if hi > first:
            r = reward_terms(np.array(self.positions[first:hi]), self.goal[None],
                             np.array([self.commands[self.ks[i - 1]] for i in range(first, hi)]))
            # sequential sums from the running totals (as adding row by row would)
            cum = np.cumsum(np.concatenate([[self.cumulative_reward], r.reward]))[1:]
            cum_hits = np.cumsum(np.concatenate([[float(self.hits)], r.bonus]))[1:]
            rewards[first - lo:], hits[first - lo:] = cum, cum_hits
            self.cumulative_reward, self.hits = float(cum[-1]), int(cum_hits[-1])
        self._scored = hi
        t = [rr.TimeColumn(SIM_TIME, duration=self.scene.sim_times(self.ks[lo:hi]))]
        self.rec.send_columns(f'{self.metrics}/cumulative_reward', t,
                              rr.Scalars.columns(scalars=rewards))
        self.rec.send_columns(f'{self.metrics}/hits', t, rr.Scalars.columns(scalars=hits))

    def log_trajectory(self) -> None:
        """The path so far as segments coloured by time (dark: early, bright: late)."""
        if len(self.positions) < 2:
            return
        p = np.array(self.positions)
        segments = np.stack([p[:-1], p[1:]], 1)
        ks = np.minimum(np.array(self.ks[:-1]), self.horizon - 1)
        _time(self.rec, self.scene.offset_ns + self.ks[-1] * self.scene.info.dt_ns)
        self.rec.log(f'{self.path}/trajectory', rr.LineStrips2D(segments, radii=0.004,
                                                               colors=self._colours[ks]))

    def finish(self) -> None:
        """Send everything still buffered (also when an episode stops early)."""
        self.flush()


def fleet_episode_key(info: EpisodeInfo) -> tuple:
    """What robots' episode messages share when they are one fleet episode (one simulator's
    draw): index, stamps, horizon, the flow and its parameters."""
    return (info.index, info.start_ns, info.dt_ns, info.horizon, info.params, info.flow,
            info.flow_hash)


class FleetScenes:
    """The scenes that the loggers of several robots share: the robots of one fleet episode
    (the same stamps and flow) are one scene (root episode_NNNN), a track each; a robot in an
    episode of its own (another flow draw: a simulator of its own) keeps its namespace's."""

    def __init__(self) -> None:
        self.scenes: dict[tuple, EpisodeScene] = {}
        self.tracks: list[str] = []
        """Every logger's track name (the blueprint's metrics views show them all)."""
        self.announced: set[str] = set()
        """Scene roots a logger sent the blueprint for (once per scene, not per robot)."""

    def scene(self, rec: rr.RecordingStream, info: EpisodeInfo, namespace: str,
              config: VizConfig) -> EpisodeScene:
        key = fleet_episode_key(info)
        scene = self.scenes.get(key)
        if scene is None:
            shared = episode_root(info.index)
            taken = any(s.root == shared for s in self.scenes.values())
            scene = EpisodeScene(rec, info, namespace if taken else '', config)
            self.scenes[key] = scene
        return scene


class StreamLogger:
    """Assembled steps in stamp order (and applied commands) -> one scene and track per
    episode: the live viz_node and the bag replay of `gyre viz` share this."""

    def __init__(self, rec: rr.RecordingStream, namespace: str = '',
                 config: VizConfig = VizConfig(), blueprint: str = 'episode',
                 sensed_flow: bool = False, fleet: FleetScenes | None = None,
                 colour=None) -> None:
        """blueprint: when the blueprint of the last blueprint_tabs episodes is sent: at
        every episode start (`episode`, what a watching viewer needs), once at finish()
        (`finish`: a file, looked at once written: one send instead of one per episode), or
        never (`none`: the caller sends its own). sensed_flow: draw the flow/velocity
        readings (steps must carry them) instead of the model's flow at the robot.
        fleet: the scenes shared by the loggers of a fleet's robots: the robots of one fleet
        episode are tracks named by their namespace in one scene, the field drawn once."""
        if blueprint not in BLUEPRINT_WHEN:
            raise ValueError(f'blueprint = {blueprint!r} is not one of {BLUEPRINT_WHEN}')
        self.rec, self.namespace, self.config = rec, namespace.strip('/'), config
        self.sensed_flow = sensed_flow
        self.blueprint = blueprint
        self.fleet, self.colour = fleet, colour
        if fleet is not None:
            fleet.tracks.append(self.namespace or 'robot')
        self.track: Track | None = None
        self.roots: list[str] = []
        self.steps = 0
        self.pending: dict[int, np.ndarray] = {}  # commands ahead of their episode

    def on_step(self, step: Step, ground_velocity: np.ndarray | None = None) -> None:
        self.on_steps(step.episode, [step.k], step.readings.position[:1],
                      step.readings.velocity[:1] if self.sensed_flow else None,
                      None if ground_velocity is None else
                      np.asarray(ground_velocity, dtype=np.float64).reshape(1, 2))

    def on_steps(self, info: EpisodeInfo, ks, positions: np.ndarray,
                 flows: np.ndarray | None = None,
                 ground_velocities: np.ndarray | None = None) -> None:
        """Consecutive steps ks (ascending) of one episode: positions (n, 2), and the sensed
        flows or odom's ground velocities (n, 2) where there are some."""
        track = self.track
        if track is None or track.scene.info.start_ns != info.start_ns:
            if track is not None:
                track.finish()
            if self.fleet is None:
                scene = EpisodeScene(self.rec, info, self.namespace, self.config)
                self.track = track = Track(scene, colour=self.colour)
            else:
                scene = self.fleet.scene(self.rec, info, self.namespace, self.config)
                self.track = track = Track(scene, self.namespace or 'robot', self.colour,
                                           info)
            self.roots.append(scene.root)
            first = self.fleet is None or scene.root not in self.fleet.announced
            if self.blueprint == 'episode' and first:
                self._send_blueprint()
                if self.fleet is not None:
                    self.fleet.announced.add(scene.root)
            for ns in [ns for ns in self.pending if info.step_of(ns) is not None]:
                track.command(info.step_of(ns), self.pending.pop(ns))
        ks = np.asarray(ks)
        if track.ks:
            new = ks > track.ks[-1]  # a lockstep resend of readings already drawn
            if not new.all():
                ks, positions = ks[new], positions[new]
                flows = None if flows is None else flows[new]
                ground_velocities = (None if ground_velocities is None else
                                     ground_velocities[new])
        if len(ks) == 0:
            return
        track.extend(ks, positions, flows, ground_velocities)
        self.steps += len(ks)

    def on_applied(self, stamp_ns: int, command: np.ndarray) -> None:
        k = None if self.track is None else self.track.scene.info.step_of(stamp_ns)
        if k is None:
            self.pending[stamp_ns] = command
            if len(self.pending) > 1000:
                self.pending.pop(min(self.pending))
        else:
            self.track.command(k, command)

    def _send_blueprint(self) -> None:
        tracks = ('robot',) if self.fleet is None else tuple(self.fleet.tracks)
        self.rec.send_blueprint(episode_blueprint(self.roots[-self.config.blueprint_tabs:],
                                                  tracks))

    def finish(self) -> None:
        if self.track is not None:
            self.track.finish()
        if self.blueprint == 'finish' and self.roots:
            last = self.roots[-1]
            if self.fleet is None or last not in self.fleet.announced:
                self._send_blueprint()  # a fleet's: once, by the first logger to finish
                if self.fleet is not None:
                    self.fleet.announced.add(last)


def episode_blueprint(roots: Sequence[str], tracks: Sequence[str] = ('robot',),
                      name: str = 'gyre') -> rrb.Blueprint:
    """One tab per episode: the map, and beside it the metrics and the legend; several
    tracks (policies) share each map, so a tab compares them on the same flow."""
    tabs = []
    for root in roots:
        tabs.append(rrb.Horizontal(
            # origin above the map, so the map's own y-flip transform applies (y up)
            rrb.Spatial2DView(origin=root, contents=f'{root}/map/**', name=f'{root} map',
                              visual_bounds=rrb.VisualBounds2D(x_range=[0, DOMAIN_X],
                                                               y_range=[0, DOMAIN_Y])),
            rrb.Vertical(
                *[rrb.TimeSeriesView(origin=f'{root}/metrics', name=metric,
                                     contents=[f'{root}/metrics/{t}/{metric}' for t in tracks])
                  for metric in ('distance', 'cumulative_reward', 'hits')],
                rrb.TextDocumentView(origin=f'{root}/legend', name='legend'),
                rrb.Spatial2DView(origin=f'{root}/legend/colour_bar', name='colour bar'),
                row_shares=[3, 3, 2, 3, 1]),
            column_shares=[3, 2], name=root))
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=len(tabs) - 1 if tabs else None),
                         collapse_panels=False)


# ----------------------------------------------------------------------------- reading back
