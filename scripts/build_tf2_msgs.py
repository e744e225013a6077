"""Build tf2_msgs/msg/TFMessage into this Python environment with the rosidl toolchain.

ROS 2's tf2_msgs is not among the PyPI wheels that give gyre rclpy and its messages, but the
rosidl generators and every library a message package links against are. This script writes
TFMessage's IDL (the upstream definition, `geometry_msgs/TransformStamped[] transforms`: the
same RIHS01 type hash as Jazzy's tf2_msgs, checked), runs the C, introspection, Fast DDS and
Python generators, compiles the libraries with the system's cc and c++ and installs them as
the wheels lay out theirs (sys.prefix/lib, site-packages/tf2_msgs), so that `from
tf2_msgs.msg import TFMessage` publishes /tf like any other message type. `make setup` runs
it; it does nothing when tf2_msgs is importable already (the Jazzy container's own, or an
earlier build).

  python scripts/build_tf2_msgs.py [--force]
"""
from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys
import sysconfig
import tempfile

IDL = '''#include "geometry_msgs/msg/TransformStamped.idl"

module tf2_msgs {
  module msg {
    struct TFMessage {
      sequence<geometry_msgs::msg::TransformStamped> transforms;
    };
  };
};
'''
RIHS01 = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'
"""tf2_msgs/msg/TFMessage's type hash in Jazzy (rosbags' typestore computes the same)."""
PREFIX = pathlib.Path(sys.prefix)
SITE = pathlib.Path(sysconfig.get_paths()['purelib'])
TYPESUPPORTS = ('rosidl_typesupport_c', 'rosidl_typesupport_fastrtps_c',
                'rosidl_typesupport_introspection_c')


def installed() -> bool:
    probe = 'from tf2_msgs.msg import TFMessage; TFMessage.__class__.__import_type_support__()'
    return subprocess.run([sys.executable, '-c', probe], capture_output=True).returncode == 0


def generate(work: pathlib.Path) -> pathlib.Path:
    from rosidl_generator_c.cli import GenerateC
    from rosidl_generator_py.cli import GeneratePython
    from rosidl_typesupport_c.cli import GenerateCTypesupport
    from rosidl_typesupport_fastrtps_c.cli import GenerateFastRTPSCTypesupport
    from rosidl_typesupport_introspection_c.cli import GenerateIntrospectionCTypesupport
    src = work / 'tf2_msgs' / 'msg'
    src.mkdir(parents=True)
    (src / 'TFMessage.idl').write_text(IDL)
    gen = work / 'gen'
    files = [f'{work / "tf2_msgs"}:msg/TFMessage.idl']
    for cls, name in ((GenerateC, 'c'), (GenerateIntrospectionCTypesupport, 'introspection_c'),
                      (GenerateFastRTPSCTypesupport, 'fastrtps_c'),
                      (GenerateCTypesupport, 'typesupport_c'), (GeneratePython, 'py')):
        out = gen / name / 'tf2_msgs'
        out.mkdir(parents=True)
        cls(name).generate('tf2_msgs', files, [str(PREFIX / 'share')], out)
    digest = (gen / 'c' / 'tf2_msgs' / 'msg' / 'TFMessage.json').read_text()
    if RIHS01 not in digest:
        raise SystemExit('build_tf2_msgs: the generated TFMessage has another type hash than '
                         "Jazzy's; not installed")
    return gen


def compile_libraries(gen: pathlib.Path, out: pathlib.Path) -> None:
    import numpy
    include = PREFIX / 'include'
    flags = ['-shared', '-fPIC', '-O2', f'-I{include}',
             *(f'-I{d}' for d in sorted(include.iterdir()) if d.is_dir()),
             *(f'-I{gen / k}' for k in ('c', 'introspection_c', 'fastrtps_c', 'py')),
             f'-I{sysconfig.get_paths()["include"]}', f'-I{numpy.get_include()}',
             f'-L{PREFIX / "lib"}', f'-L{out}', '-Wl,-rpath,$ORIGIN']
    cc, cxx = os.environ.get('CC', 'cc'), os.environ.get('CXX', 'c++')
    base = ['-lrosidl_runtime_c', '-lrcutils']
    jobs = [
        (cc, 'c/tf2_msgs/msg/detail/*.c', 'libtf2_msgs__rosidl_generator_c.so',
         ['-lgeometry_msgs__rosidl_generator_c']),
        (cc, 'introspection_c/tf2_msgs/msg/detail/*.c',
         'libtf2_msgs__rosidl_typesupport_introspection_c.so',
         ['-ltf2_msgs__rosidl_generator_c',
          '-lgeometry_msgs__rosidl_typesupport_introspection_c']),
        (cxx, 'fastrtps_c/tf2_msgs/msg/detail/*.cpp',
         'libtf2_msgs__rosidl_typesupport_fastrtps_c.so',
         ['-std=c++17', '-ltf2_msgs__rosidl_generator_c',
          '-lgeometry_msgs__rosidl_typesupport_fastrtps_c', '-lgeometry_msgs__rosidl_generator_c',
          '-lrosidl_typesupport_fastrtps_c', '-lfastcdr']),
        (cxx, 'typesupport_c/tf2_msgs/msg/*.cpp', 'libtf2_msgs__rosidl_typesupport_c.so',
         ['-std=c++17', '-ltf2_msgs__rosidl_generator_c', '-lrosidl_typesupport_c']),
        (cc, 'py/tf2_msgs/msg/_tf_message_s.c', 'libtf2_msgs__rosidl_generator_py.so',
         ['-ltf2_msgs__rosidl_generator_c', '-lgeometry_msgs__rosidl_generator_py',
          '-lgeometry_msgs__rosidl_generator_c']),
        *[(cc, f'py/tf2_msgs/_tf2_msgs_s.ep.{ts}.c', f'tf2_msgs_s__{ts}.so',
           ['-ltf2_msgs__rosidl_generator_py', f'-ltf2_msgs__{ts}',
            '-ltf2_msgs__rosidl_generator_c', '-lrmw']) for ts in TYPESUPPORTS],
    ]
    for compiler, pattern, name, libs in jobs:
        sources = sorted(str(p) for p in gen.glob(pattern))
        cmd = [compiler, *flags, *sources, *libs, *base, '-o', str(out / name)]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f'build_tf2_msgs: {name} did not compile:\n{r.stderr[-3000:]}')


def install(gen: pathlib.Path, out: pathlib.Path) -> None:
    lib = PREFIX / 'lib'
    for so in out.glob('libtf2_msgs__*.so'):
        shutil.copy2(so, lib / so.name)
    package = SITE / 'tf2_msgs'
    shutil.rmtree(package, ignore_errors=True)
    shutil.copytree(gen / 'py' / 'tf2_msgs' / 'msg', package / 'msg',
                    ignore=shutil.ignore_patterns('*.c'))
    (package / '__init__.py').write_text('"""tf2_msgs, built by gyre\'s '
                                         'scripts/build_tf2_msgs.py."""\n')
    for so in out.glob('tf2_msgs_s__*.so'):
        shutil.copy2(so, package / so.name)
    share = PREFIX / 'share' / 'tf2_msgs' / 'msg'
    share.mkdir(parents=True, exist_ok=True)
    (share / 'TFMessage.idl').write_text(IDL)
    index = PREFIX / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True, exist_ok=True)
    (index / 'tf2_msgs').write_text('')


def main() -> int:
    if installed() and '--force' not in sys.argv:
        print('build_tf2_msgs: tf2_msgs is importable already')
        return 0
    os.environ.setdefault('AMENT_PREFIX_PATH', str(PREFIX))
    with tempfile.TemporaryDirectory(prefix='gyre-tf2-') as tmp:
        work = pathlib.Path(tmp)
        gen = generate(work)
        out = work / 'out'
        out.mkdir()
        compile_libraries(gen, out)
        install(gen, out)
    if not installed():
        raise SystemExit('build_tf2_msgs: built, but `from tf2_msgs.msg import TFMessage` '
                         'still fails in this environment')
    print(f'build_tf2_msgs: tf2_msgs/msg/TFMessage built and installed into {PREFIX}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
