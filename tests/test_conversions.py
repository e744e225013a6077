"""Round trips of every message conversion of the contract's codec, through rclpy's
serialization (what DDS carries)."""
import json

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from gyre_agent.contract import codec as dec
from gyre_agent.contract import codec as enc
from gyre_agent.contract.episode import EpisodeInfo
from gyre_agent.contract.sensors import SENSORS
from geometry_msgs.msg import PoseArray, PoseStamped, Twist, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

DG_PARAMS = (('A', 0.1), ('eps', 0.25), ('omega', 1.5))


def wire(msg, cls):
    """Through CDR and back, as DDS carries it."""
    return deserialize_message(serialize_message(msg), cls)


def test_readings_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        ns = int(rng.integers(0, 2**31 * 10**9))
        pos, vel, g = rng.uniform(-2, 2, 2), rng.normal(size=2), rng.uniform(0, 2, 2)
        zeta = float(rng.normal())
        odom = wire(enc.odom_msg(ns, pos, vel), Odometry)
        assert dec.stamp_to_ns(odom.header.stamp) == ns
        assert np.array_equal(dec.odom_position(odom), pos)
        assert np.array_equal(dec.odom_ground_velocity(odom), vel)
        assert odom.header.frame_id == 'odom' and odom.child_frame_id == 'base_link'
        v = wire(enc.sensor_msg(SENSORS['velocity'], ns, vel), Vector3Stamped)
        assert np.array_equal(dec.sensor_value(SENSORS['velocity'], v), vel)
        z = wire(enc.sensor_msg(SENSORS['vorticity'], ns, zeta), Vector3Stamped)
        assert dec.sensor_value(SENSORS['vorticity'], z) == [zeta] and z.vector.z == zeta
        goal = wire(enc.goal_msg(ns, g), PoseStamped)
        assert np.array_equal(dec.goal_position(goal), g)
        p = wire(enc.flow_params_msg(DG_PARAMS), Float64MultiArray)
        assert dec.flow_params(p) == DG_PARAMS  # the names ride in the layout label
        assert list(p.data) == [0.1, 0.25, 1.5] and p.layout.dim[0].label == 'A,eps,omega'
        u = rng.uniform(-0.2, 0.2, 2)
        applied = wire(enc.twist_stamped_msg(ns, u), TwistStamped)
        assert np.array_equal(dec.twist_command(applied), u)
        assert np.array_equal(dec.twist_command(wire(dec.fill_twist(Twist(), u), Twist)), u)
    with pytest.raises(ValueError, match='does not fit'):
        enc.clock_msg(2**31 * 10**9)


def test_episode_info_round_trip_and_versions():
    info = EpisodeInfo(3, 10**12, 10**8, 800, (0.5, 0.25), (1.5, 0.75),
                       (('A', 0.1), ('eps', 0.3), ('omega', 1.2)), 'paper', 7)
    back = EpisodeInfo.from_json(wire(enc.episode_msg(info), String).data)
    assert back == info
    # messages of earlier builds carried the double gyre's parameters as top-level keys
    old = json.loads(info.to_json())
    del old['params']
    old.update(A=0.1, eps=0.3, omega=1.2)
    assert EpisodeInfo.from_json(json.dumps(old)) == info
    old.update(flow='gridded:/x.nc', A=0.0, eps=0.0, omega=0.0)
    assert EpisodeInfo.from_json(json.dumps(old)).params == ()
    with pytest.raises(ValueError, match='params'):
        EpisodeInfo.from_json(info.to_json().replace('[["A", 0.1]', '[["A", 0.1, 2]'))
    assert info.step_of(10**12 + 5 * 10**8) == 5 and info.step_of(10**12 + 801 * 10**8) is None
    assert info.step_of(10**12 + 5) is None
    with pytest.raises(ValueError, match='contract version 2'):
        EpisodeInfo.from_json(info.to_json().replace('"contract": 1', '"contract": 2'))
    with pytest.raises(ValueError, match='not JSON'):
        EpisodeInfo.from_json('{oops')
    with pytest.raises(ValueError, match='must hold'):
        dec.flow_params(Float64MultiArray(data=[1.0, 2.0]))


def test_flow_params_read_by_layout_label_including_earlier_recordings():
    names = ('A', 'eps', 'omega')
    legacy = Float64MultiArray(data=[0.1, 1.5, 0.25])  # earlier builds: [A, omega, eps]
    assert dec.flow_params(legacy, names) == DG_PARAMS
    legacy.layout.dim = [MultiArrayDimension(label='A,omega,eps', size=3, stride=3)]
    assert dec.flow_params(legacy, names) == DG_PARAMS
    other = Float64MultiArray(data=[0.1, 0.25, 1.5])
    other.layout.dim = [MultiArrayDimension(label='A,eps,speed', size=3, stride=3)]
    assert dec.flow_params(other) == (('A', 0.1), ('eps', 0.25), ('speed', 1.5))  # any flow
    with pytest.raises(ValueError, match="labelled 'A,eps,speed'"):
        dec.flow_params(other, names)


def test_fast_decode_many_equals_fast_decode_and_flags_other_layouts():
    rng = np.random.default_rng(1)
    msgs = {'odom': [], 'flow/velocity': [], 'flow/vorticity': [], 'cmd_vel/applied': []}
    for i in range(40):
        ns = int(rng.integers(0, 2**31 * 10**9))
        pos, vel = rng.uniform(-2, 2, 2), rng.normal(size=2)
        odom = enc.odom_msg(ns, pos, vel)
        if i % 7 == 3:  # another frame id: another message length, read as its own group
            odom.header.frame_id = 'world_frame'
        msgs['odom'].append(bytes(serialize_message(odom)))
        msgs['flow/velocity'].append(bytes(serialize_message(
            enc.sensor_msg(SENSORS['velocity'], ns, vel))))
        msgs['flow/vorticity'].append(bytes(serialize_message(
            enc.sensor_msg(SENSORS['vorticity'], ns, float(rng.normal())))))
        msgs['cmd_vel/applied'].append(
            bytes(serialize_message(enc.twist_stamped_msg(ns, rng.uniform(-0.2, 0.2, 2)))))
    # same length, another frame id length: its layout differs, so it is not read as a row
    odd = bytearray(msgs['odom'][5])
    odd[12] += 4
    msgs['odom'][5] = bytes(odd)
    msgs['odom'].append(msgs['odom'][0][:40])  # cut short: no layout at all
    msgs['odom/state'] = msgs['odom']
    for base, datas in msgs.items():
        stamps, values, ok = dec.fast_decode_many(base, datas)
        for i, data in enumerate(datas):
            if base.startswith('odom') and i in (5, 40):
                assert not ok[i]
                continue
            assert ok[i], (base, i)
            ns, value = dec.fast_decode(base, data)
            if base == 'odom/state':
                value = np.concatenate(value)  # position, then ground velocity
            assert stamps[i] == ns and np.array_equal(values[i], value), (base, i)
    assert dec.fast_decode('odom', msgs['odom'][40]) is None
    with pytest.raises(ValueError, match="no 'goal_pose'"):
        dec.fast_decode_many('goal_pose', [])


def tf_msg(ns, position, frame_id, child_frame_id):
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage  # built by scripts/build_tf2_msgs.py (make setup)
    t = TransformStamped()
    enc.fill_stamp(t.header.stamp, ns)
    t.header.frame_id, t.child_frame_id = frame_id, child_frame_id
    t.transform.translation.x, t.transform.translation.y = map(float, position)
    t.transform.rotation.w = 1.0
    return TFMessage(transforms=[t])


def test_raw_cdr_encoders_equal_rclpy_serialization():
    rng = np.random.default_rng(2)
    for _ in range(50):
        ns = int(rng.integers(0, 2**31 * 10**9))
        pos, vel, u = rng.uniform(-2, 2, 2), rng.normal(size=2), rng.uniform(-0.2, 0.2, 2)
        zeta = float(rng.normal())
        # ('map', 'robot1/base'): strings whose ends fall on the doubles' 8-byte alignment
        for frames in (('map', 'robot1/base'), ('odom', 'base_link'),
                       ('odom', 'robot1/base_link')):
            e = enc.Encoder(*frames)
            vs, zs = SENSORS['velocity'], SENSORS['vorticity']
            pairs = [(e.clock(ns), enc.clock_msg(ns)),
                     (e.odom(ns, pos, vel), enc.odom_msg(ns, pos, vel, *frames)),
                     (e.sensor(vs, ns, vel), enc.sensor_msg(vs, ns, vel, frames[0])),
                     (e.sensor(zs, ns, zeta), enc.sensor_msg(zs, ns, zeta, frames[0])),
                     (e.twist_stamped(ns, u), enc.twist_stamped_msg(ns, u, frames[0])),
                     (dec.twist_cdr(u), dec.fill_twist(Twist(), u))]
            for raw, msg in pairs:
                if frames[0] == 'map':  # no alignment padding: byte for byte
                    assert raw == bytes(serialize_message(msg)), type(msg).__name__
                # padding bytes are left unset by Fast CDR: compare what a reader decodes
                assert deserialize_message(raw, type(msg)) == msg, type(msg).__name__
            tf = tf_msg(ns, pos, *frames)  # /tf always has padding before its doubles
            assert deserialize_message(e.tf(ns, pos), type(tf)) == tf
    with pytest.raises(ValueError, match='does not fit'):
        enc.Encoder().odom(2**31 * 10**9, pos, vel)


def test_a_fleets_tf_batch_decodes_as_one_transform_per_robot():
    frames = [('odom', 'base_link'), ('robot_1/odom', 'robot_1/base_link'), ('o', 'b')]
    positions = np.array([[0.1, 0.2], [1.9, 0.7], [1.0, 0.5]])
    raw = enc.TfBatch(frames).encode(12345678901, positions)
    want = tf_msg(12345678901, positions[0], *frames[0])
    want.transforms = [tf_msg(12345678901, p, *f).transforms[0] for p, f in zip(positions, frames)]
    assert deserialize_message(raw, type(want)) == want


def test_fleet_batches_round_trip_and_refuse_what_does_not_fit():
    fields = enc.fleet_fields()
    assert fields == ('x', 'y', 'v_x', 'v_y', 'zeta')
    values = np.random.default_rng(1).normal(size=(4, len(fields)))
    ns = 12 * 10**9 + 345
    msg = wire(enc.fleet_batch_msg(ns, fields, values), Float64MultiArray)
    stamp, names, back = dec.fleet_batch(msg, fields)
    assert stamp == ns and names == fields and np.array_equal(back, values)
    sensed = {'velocity': values[:, 2:4], 'vorticity': values[:, 4:]}
    stamp, pos, got, _ = dec.fleet_readings(wire(enc.fleet_readings_msg(ns, values[:, :2], sensed),
                                              Float64MultiArray))
    assert stamp == ns and np.array_equal(pos, values[:, :2])
    assert got.keys() == sensed.keys() and all(np.array_equal(got[k], sensed[k]) for k in got)
    cmd = wire(enc.fleet_batch_msg(ns, dec.FLEET_CMD_FIELDS, [[2, 0.1, -0.2]]),
               Float64MultiArray)
    assert dec.fleet_batch(cmd, dec.FLEET_CMD_FIELDS)[2].tolist() == [[2.0, 0.1, -0.2]]
    with pytest.raises(ValueError, match=r"\['robot', 'u_x', 'u_y'\] labelled 'x,y,v_x"):
        dec.fleet_batch(msg, dec.FLEET_CMD_FIELDS)
    short = wire(enc.fleet_batch_msg(ns, fields, values), Float64MultiArray)
    short.data = list(short.data)[:-1]
    with pytest.raises(ValueError, match='holds 21 numbers'):
        dec.fleet_batch(short)
    with pytest.raises(ValueError, match='dims'):
        dec.fleet_batch(Float64MultiArray(data=[1.0, 2.0]))
    bad = wire(enc.fleet_batch_msg(ns, fields, values), Float64MultiArray)
    bad.data = [0.5] + list(bad.data)[1:]
    with pytest.raises(ValueError, match='is not a time'):
        dec.fleet_batch(bad)


def test_neighbours_bytes_read_as_rclpys_message_and_fleet_readings_carry_them():
    offsets = np.array([0.25, -0.5, 1.0, 0.125, -0.75, 0.0])
    ns = 7 * 10**9 + 11
    raw = enc.Encoder('robot_2/odom', 'robot_2/base_link').neighbours(ns, offsets)
    want = enc.neighbours_msg(ns, offsets, 'robot_2/base_link')
    back = deserialize_message(raw, PoseArray)  # (rclpy leaves its padding bytes unset)
    assert back == want and len(raw) == len(serialize_message(want))
    assert back.header.frame_id == 'robot_2/base_link' and len(back.poses) == 3
    assert np.array_equal(dec.neighbour_offsets(back), offsets)
    assert np.array_equal(dec.decode('neighbours', back), offsets)
    rng = np.random.default_rng(2)
    pos, near = rng.normal(size=(4, 2)), rng.normal(size=(4, 4))
    sensed = {'velocity': rng.normal(size=(4, 2)), 'vorticity': rng.normal(size=(4, 1))}
    msg = wire(enc.fleet_readings_msg(ns, pos, sensed, near), Float64MultiArray)
    assert msg.layout.dim[1].label == 'x,y,v_x,v_y,zeta,n1_dx,n1_dy,n2_dx,n2_dy'
    stamp, got_pos, got, got_near = dec.fleet_readings(msg)
    assert stamp == ns and np.array_equal(got_pos, pos) and np.array_equal(got_near, near)
    assert dec.fleet_readings(wire(enc.fleet_readings_msg(ns, pos, sensed),
                                   Float64MultiArray))[3] is None
    odd = wire(enc.fleet_batch_msg(ns, enc.fleet_fields() + ('n1_dx', 'n2_dx'),
                                   np.zeros((4, 7))), Float64MultiArray)
    with pytest.raises(ValueError, match=r'followed by n1_dx, n1_dy, \.\.\. \(neighbours\)'):
        dec.fleet_readings(odd)
