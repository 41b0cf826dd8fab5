"""Point the ROS 2 wheels' exported CMake files at this interpreter.

The PyPI wheels were built in a manylinux image and their exported
``*__rosidl_generator_pyExport.cmake`` files name that image's Python and numpy
include directories. Interface packages that depend on them (elbow_msgs on
std_msgs) then fail to configure. Rewrite those paths to the ones of the
interpreter running this script. Idempotent: files already fixed are left alone.
"""

import sys
import sysconfig
from pathlib import Path

import numpy

BUILD_IMAGE_PREFIX = '/opt/python/cp311-cp311'
REPLACEMENTS = {
    f'{BUILD_IMAGE_PREFIX}/lib/python3.11/site-packages/numpy/_core/include': numpy.get_include(),
    f'{BUILD_IMAGE_PREFIX}/include/python3.11': sysconfig.get_paths()['include'],
}


def main() -> int:
    prefix = Path(sys.prefix)
    changed = 0
    for path in (prefix / 'share').glob('*/cmake/*.cmake'):
        text = path.read_text()
        if BUILD_IMAGE_PREFIX not in text:
            continue
        for old, new in REPLACEMENTS.items():
            text = text.replace(old, new)
        path.write_text(text)
        changed += 1
    for new in REPLACEMENTS.values():
        if not Path(new).is_dir():
            print(f'fix_ros_wheel_cmake: {new} does not exist', file=sys.stderr)
            return 1
    print(f'fix_ros_wheel_cmake: rewrote {changed} CMake files under {prefix / "share"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
