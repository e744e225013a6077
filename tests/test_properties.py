"""Property-based tests (hypothesis) of what reads bytes from peers and files: the CDR
decoders, the MCAP reader, the reading assembler and the dataset builder, on random and
mutated input. They may refuse input only with the project's named errors (or, for the
decoders, by answering None / not ok), never with another exception, and nothing non-finite
becomes a transition."""
from __future__ import annotations

import json
import math
import pathlib
import shutil
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message

from gyre_agent.contract import codec, topics
from gyre_agent.contract.assembler import ReadingAssembler
from gyre_agent.contract.episode import EpisodeInfo
from gyre_agent.contract.sensors import SENSORS
from gyre_agent.observations import ObservationSpec
from gyre_sim.simulator import SimConfig, Simulator
from gyre_trainer.data.dataset import build_transitions
from gyre_trainer.data.mcap import BagError, read_mcap

DG = (('A', 0.1), ('eps', 0.2), ('omega', 1.0))
"""The double gyre's parameter vector of the episodes these tests build."""

BASES = ['odom', 'odom/state', 'cmd_vel/applied', 'cmd_vel/stamped', 'flow/velocity',
         'flow/vorticity']
SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])


def real_messages() -> dict[str, bytes]:
    enc = codec.Encoder()
    ns, p, v = 123_456_789_000, np.array([0.5, 0.25]), np.array([0.1, -0.2])
    return {'odom': enc.odom(ns, p, v), 'odom/state': enc.odom(ns, p, v),
            'cmd_vel/applied': enc.twist_stamped(ns, v), 'cmd_vel/stamped':
            enc.twist_stamped(ns, v), 'flow/velocity': enc.sensor(SENSORS['velocity'], ns, v),
            'flow/vorticity': enc.sensor(SENSORS['vorticity'], ns, 1.5)}


REAL = real_messages()


@st.composite
def mutated(draw, base: str):
    """A real message of the topic with bytes flipped, cut or appended, or random bytes."""
    data = bytearray(REAL[base])
    how = draw(st.sampled_from(['random', 'flip', 'cut', 'grow']))
    if how == 'random':
        return draw(st.binary(max_size=900))
    if how == 'flip':
        for i in draw(st.lists(st.integers(0, len(data) - 1), min_size=1, max_size=8)):
            data[i] = draw(st.integers(0, 255))
    elif how == 'cut':
        data = data[:draw(st.integers(0, len(data)))]
    else:
        data += draw(st.binary(min_size=1, max_size=64))
    return bytes(data)


@pytest.mark.parametrize('base', BASES)
@SETTINGS
@given(data=st.data())
def test_fast_decoders_answer_or_decline_never_raise(base, data):
    blobs = [data.draw(mutated(base)) for _ in range(data.draw(st.integers(1, 6)))]
    for blob in blobs:
        out = codec.fast_decode(base, blob)
        if out is not None:
            stamp, value = out
            assert stamp >= 0
    stamps, values, ok = codec.fast_decode_many(base, blobs)
    assert stamps.shape == (len(blobs),) and ok.shape == (len(blobs),)
    assert values.shape == (len(blobs), codec.width(base))
    for i, blob in enumerate(blobs):  # the batch agrees with the one-by-one decoder
        one = codec.fast_decode(base, blob)
        if ok[i]:
            assert one is not None and stamps[i] == one[0]


@SETTINGS
@given(body=st.binary(max_size=4000), cut=st.integers(0, 20000), flips=st.lists(
    st.tuples(st.integers(0, 20000), st.integers(0, 255)), max_size=20))
def test_mcap_reader_raises_only_bag_errors(tmp_path_factory, recorded_file, body, cut, flips):
    """Random bytes after the magic, a real recording cut anywhere, or with bytes flipped:
    messages, a warning or a BagError, nothing else (no MemoryError, no struct.error)."""
    d = tmp_path_factory.mktemp('m')
    real = bytearray(recorded_file.read_bytes())
    for i, b in flips:
        if 8 <= i < len(real):
            real[i] = b
    for name, blob in (('random.mcap', b'\x89MCAP0\r\n' + body),
                       ('cut.mcap', bytes(real[:max(8, cut)])), ('flipped.mcap', bytes(real))):
        path = d / name
        path.write_bytes(blob)
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            try:
                for m in read_mcap(path):
                    assert isinstance(m.data, (bytes, memoryview))
            except BagError:
                pass


@SETTINGS
@given(flips=st.lists(st.tuples(st.integers(0, 100000), st.integers(0, 255)), min_size=1,
                      max_size=30))
def test_dataset_from_a_mutated_recording_is_finite_or_refused(tmp_path_factory,
                                                               recorded_file, flips):
    real = bytearray(recorded_file.read_bytes())
    for i, b in flips:
        if 8 <= i < len(real):
            real[i] = b
    path = tmp_path_factory.mktemp('d') / 'bag.mcap'
    path.write_bytes(bytes(real))
    spec = ObservationSpec('velocity_history', 3)
    from gyre_trainer.data.mcap import read_messages
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        try:
            (trans,), _ = build_transitions(read_messages([path]), [spec])
        except BagError:
            return
    for name in ('obs', 'next_obs', 'action', 'reward'):
        assert np.isfinite(getattr(trans, name)).all(), name


def _info(index: int, start: int, horizon: int = 3) -> EpisodeInfo:
    return EpisodeInfo(index, start, 100, horizon, (0.3, 0.4), (1.5, 0.5), DG,
                       'paper', 0)


@SETTINGS
@given(events=st.lists(st.tuples(st.sampled_from(['episode', 'goal', 'params', 'odom',
                                                  'velocity']),
                                 st.integers(0, 40), st.floats(allow_nan=True)),
                       max_size=120))
def test_assembler_never_raises_and_releases_in_stamp_order(events):
    asm = ReadingAssembler(frozenset({'velocity', 'params'}))
    released = []
    for kind, i, x in events:
        ns = i * 100
        if kind == 'episode':
            asm.on_episode(_info(i, ns))
        elif kind == 'goal':
            asm.on_goal(ns, np.array([x, 0.5]))
        elif kind == 'params':
            asm.on_params((('A', 0.1), ('eps', 0.2), ('omega', 1.0)))
        elif kind == 'odom':
            asm.on_odom(ns, np.array([0.5, x]))
        else:
            asm.on_sensor('velocity', ns, np.array([x, 0.0]))
        released += [s.stamp_ns for s in asm.pop_ready()]
    assert released == sorted(released) and len(set(released)) == len(released)


@pytest.fixture(scope='module')
def recorded_file(tmp_path_factory) -> pathlib.Path:
    """A real recording of two short episodes (the simulator's messages, the recorder's
    writer), as one .mcap file."""
    from gyre_trainer.data.recorder_node import BagSink
    out = tmp_path_factory.mktemp('bag') / 'bag'
    sim = Simulator(SimConfig(seed=3, horizon=20, episodes=2))
    enc = codec.Encoder()
    sink = BagSink(out)
    t = [0]

    def write(name, data):
        t[0] += 1
        sink.write('/' + name.lstrip('/'), topics.topic(name).msg_type, t[0], data)

    for _ in range(2):
        sim.begin_episode()
        for name, msg in sim.episode_messages():
            write(name, bytes(serialize_message(msg)))
        for name, data in sim.reading_messages(enc):
            write(name, data)
        for _ in range(20):
            ns = sim.stamp_ns
            res = sim.step(np.array([0.1, -0.1]))
            write(topics.CMD_APPLIED, enc.twist_stamped(ns, res.applied))
            for name, data in sim.reading_messages(enc):
                write(name, data)
        sink.flush()
    sink.close()
    files = sorted(out.rglob('*.mcap'))
    single = tmp_path_factory.mktemp('one') / 'bag.mcap'
    shutil.copyfile(files[0], single)
    return single


# ----------------------------------------------------------------------------- well-formed
# messages with extreme values (structure-aware: valid JSON and valid CDR, hostile content)
EXTREME_NUMBERS = st.one_of(
    st.sampled_from([0, -1, 1, 2**31, 2**63, -2**63, 2**64 + 1, 10**30, 0.0, -0.0, 1e308,
                     -1e308, 5e-324, float('nan'), float('inf'), float('-inf')]),
    st.integers(), st.floats(allow_nan=True, allow_infinity=True))
EXTREME_VALUES = st.one_of(EXTREME_NUMBERS, st.booleans(), st.none(), st.text(max_size=20),
                           st.lists(EXTREME_NUMBERS, max_size=3))
EPISODE_KEYS = ['index', 'start_ns', 'dt_ns', 'horizon', 'start', 'goal', 'params',
                'preset', 'seed', 'contract']


@st.composite
def episode_texts(draw):
    """An episode message's JSON with some fields replaced by extreme values of any type,
    some left out; NaN and Infinity written as Python's json writes them."""
    good = json.loads(EpisodeInfo(3, 10**9, 10**8, 800, (0.3, 0.4), (1.0, 0.5), DG,
                                  'paper', 7).to_json())
    for key in draw(st.lists(st.sampled_from(EPISODE_KEYS), max_size=4, unique=True)):
        if draw(st.booleans()):
            good[key] = draw(EXTREME_VALUES)
        else:
            del good[key]
    return json.dumps(good)


@SETTINGS
@given(episode_texts())
def test_an_episode_message_is_valid_or_refused_by_name(text):
    try:
        info = EpisodeInfo.from_json(text)
    except ValueError as e:
        assert str(e).startswith('episode message'), e
        return
    for name in ('index', 'start_ns', 'dt_ns', 'horizon', 'seed'):
        v = getattr(info, name)
        assert isinstance(v, int) and not isinstance(v, bool) and v >= 0, (name, v)
    assert info.dt_ns >= 1 and info.horizon >= 1 and info.end_ns < 2**31 * 10**9
    assert all(math.isfinite(x) for x in (*info.start, *info.goal, *info.param_values))


@SETTINGS
@given(st.lists(EXTREME_NUMBERS, max_size=5))
def test_flow_params_of_any_length_and_value_decode_or_are_refused(values):
    from std_msgs.msg import Float64MultiArray
    msg = Float64MultiArray(data=[float(v) if not isinstance(v, bool) else float(v)
                                  for v in values if _fits_double(v)])
    try:
        got = codec.flow_params(msg)
    except ValueError:
        return
    assert len(msg.data) == 3 and [n for n, _ in got] == ['A', 'omega', 'eps']  # unlabelled


def _fits_double(v) -> bool:
    try:
        float(v)
    except OverflowError:
        return False
    return True


@SETTINGS
@given(st.integers(0, 2**31 - 1), st.integers(0, 2**32 - 1),
       st.lists(st.sampled_from([0.0, 1.0, -1e308, 1e308, float('nan'), float('inf')]),
                min_size=4, max_size=4))
def test_extreme_stamps_and_values_in_valid_cdr_decode_or_decline(sec, nanosec, xs):
    """A well-formed Odometry / Vector3Stamped with extreme stamps (far future, nanosec past a
    second) and non-finite values: the fast decoders answer or decline, the assembler takes
    them without raising, and nothing non-finite is released as a step."""
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry
    odom = Odometry()
    odom.header.stamp.sec, odom.header.stamp.nanosec = sec, nanosec
    odom.pose.pose.position.x, odom.pose.pose.position.y = xs[0], xs[1]
    vec = Vector3Stamped()
    vec.header.stamp = odom.header.stamp
    vec.vector.x, vec.vector.y = xs[2], xs[3]
    asm = ReadingAssembler(frozenset({'velocity'}))
    asm.on_episode(EpisodeInfo(0, 0, 10**8, 800, (0.3, 0.4), (1.0, 0.5), DG,
                               'paper', 7))
    for base, msg in (('odom', odom), ('flow/velocity', vec)):
        got = codec.fast_decode(base, bytes(serialize_message(msg)))
        if got is None:
            continue
        ns, value = got
        assert ns == sec * 10**9 + nanosec
        if base == 'odom':
            asm.on_odom(ns, value)
        else:
            asm.on_sensor('velocity', ns, value)
    for step in asm.pop_ready():  # released only as a step of the episode's grid
        assert step.k == step.episode.step_of(step.stamp_ns)
