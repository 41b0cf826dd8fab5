"""Reading standard ROS 2 parameter files without ROS.

The nodes get their parameters from these files through rclpy (--params-file);
the core classes and the offline loop read the very same files with this, so
both run on the same numbers.
"""

from __future__ import annotations

from pathlib import Path

import yaml


def yaml_problem(exc: Exception) -> str:
    """A YAML parse error on one line: where and what (PyYAML's own text spans several)."""
    mark = getattr(exc, 'problem_mark', None)
    where = f'line {mark.line + 1}, column {mark.column + 1}: ' if mark is not None else ''
    what = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
    return where + ' '.join(str(what).split())


def read_yaml_mapping(path: str | Path, what: str, error=ValueError) -> dict:
    """The top-level mapping of a YAML file; ``error`` with one line naming the file
    (as ``what``, e.g. 'parameters file') if it cannot be read, parsed, or is no mapping."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise error(f'{path}: cannot read {what} ({exc.strerror})') from None
    except yaml.YAMLError as exc:
        raise error(f'{path}: not valid YAML ({yaml_problem(exc)})') from None
    if not isinstance(data, dict):
        raise error(f'{path}: expected a mapping in the {what}')
    return data


def load_ros_parameters(path: str | Path, node_name: str) -> dict:
    """The ``ros__parameters`` mapping for ``node_name`` (or ``/**``) in a ROS 2 params file."""
    data = read_yaml_mapping(path, f'parameters file (top key {node_name!r})')
    for key in (node_name, '/' + node_name, '/**'):
        if key in data:
            node = data[key]
            break
    else:
        raise ValueError(f'{path}: no {node_name!r} section (top keys: {sorted(map(str, data))})')
    if not isinstance(node, dict) or not isinstance(node.get('ros__parameters'), dict):
        raise ValueError(f'{path}: {node_name!r} must contain a ros__parameters mapping')
    return dict(node['ros__parameters'])


def parameter_comments(path: str | Path) -> dict[str, str]:
    """The end-of-line comment of each ``key: value  # comment`` line of a parameters file.

    The shipped files justify every value in such a comment; the nodes use it as
    the parameter's description, so `ros2 param describe` shows the same reason.
    """
    comments = {}
    for line in Path(path).read_text().splitlines():
        key, sep, rest = line.strip().partition(':')
        if sep and '#' in rest and not key.startswith('#') and ' ' not in key:
            comments[key] = rest.split('#', 1)[1].strip()
    return comments
