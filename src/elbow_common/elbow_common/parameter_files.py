"""Standard ROS 2 parameter files and ``--ros-args``, read without ROS.

The nodes get their parameters through rclpy (``--params-file``, ``-p``); the core classes,
the offline loop and the start-up checks read the very same files with this module, so
both sides agree on which value a node gets and where it came from:

* ``load_ros_parameters``: the ``ros__parameters`` a file gives one node;
* ``node_overrides``: every override a node gets from its command line, with its origin,
  resolved as rcl resolves it (node-name patterns with ``*`` and ``**``, file order, ``-p``
  last), so a node can refuse an unknown name (a typo) instead of ignoring it;
* ``unknown_sections``: file sections that no node of the graph would ever read.
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass
from pathlib import Path

import yaml


class RclLoader(yaml.SafeLoader):
    """PyYAML's safe loader, reading numbers as rcl's parameter parser reads them: YAML 1.1
    wants a dot in a float, so PyYAML leaves ``1e-4`` or ``7e6`` a string where rcl reads a
    double (a file with ``integration_step_s: 1e-4`` would be refused for a type it has)."""


RclLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$'),
    list('-+0123456789.'))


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
        data = yaml.load(path.read_text(encoding='utf-8'), Loader=RclLoader)
    except OSError as exc:
        raise error(f'{path}: cannot read {what} ({exc.strerror})') from None
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise error(f'{path}: not valid YAML ({yaml_problem(exc)})') from None
    if not isinstance(data, dict):
        raise error(f'{path}: expected a mapping in the {what}')
    return data


# ------------------------------------------------------------------------------ node names
def node_pattern_matches(pattern: str, fully_qualified_name: str) -> bool:
    """True if a parameter-file key (``fk_node``, ``/arm/fk_node``, ``/**``, ``/**/fk_node``,
    ``/*/fk_node``) selects the node ``fully_qualified_name`` (``/ns/name``), as rcl does:
    a key without a leading slash is absolute (``fk_node`` = ``/fk_node``), ``*`` matches
    within one name token and ``**`` any number of tokens."""
    if not pattern.startswith('/'):
        pattern = '/' + pattern
    pat = [t for t in pattern.split('/') if t]
    name = [t for t in fully_qualified_name.split('/') if t]

    def match(i: int, j: int) -> bool:
        if i == len(pat):
            return j == len(name)
        if pat[i] == '**':
            return any(match(i + 1, k) for k in range(j, len(name) + 1))
        return j < len(name) and fnmatch.fnmatchcase(name[j], pat[i]) and match(i + 1, j + 1)
    return match(0, 0)


def base_name(pattern: str) -> str:
    """The node-name token of a file key: ``/**/fk_node`` -> ``fk_node``, ``/**`` -> ``**``."""
    tokens = [t for t in pattern.split('/') if t]
    return tokens[-1] if tokens else ''


def _sections(data: dict):
    """(key, ros__parameters mapping) of every section of a parameters file."""
    for key, entry in data.items():
        params = entry.get('ros__parameters') if isinstance(entry, dict) else None
        yield str(key), params


def load_ros_parameters(path: str | Path, node_name: str, namespace: str = '/') -> dict:
    """The ``ros__parameters`` a ROS 2 parameters file gives ``node_name`` in ``namespace``
    (every matching section merged in file order, as rcl does). ValueError with one line if
    the file cannot be read, or has no section for the node."""
    data = read_yaml_mapping(path, 'parameters file')
    fqn = _fqn(node_name, namespace)
    out: dict = {}
    found = False
    for key, params in _sections(data):
        if not node_pattern_matches(key, fqn):
            continue
        if not isinstance(params, dict):
            raise ValueError(f'{path}: section {key!r} must contain a ros__parameters mapping')
        out.update(params)
        found = True
    if not found:
        raise ValueError(f'{path}: no section for {fqn} (top keys: {sorted(map(str, data))})')
    return out


def _fqn(name: str, namespace: str) -> str:
    namespace = '/' + namespace.strip('/') if namespace.strip('/') else ''
    return f'{namespace}/{name}'


# ------------------------------------------------------------------------------ --ros-args
def ros_arguments(argv) -> list[tuple[str, str]]:
    """(flag, value) pairs of the ``--params-file``, ``-p`` and ``-r`` ROS arguments, in order
    (``--param``/``--remap`` spelled as their short forms)."""
    args, out, inside = list(argv), [], False
    for i, a in enumerate(args):
        if a == '--ros-args':
            inside = True
        elif a == '--':
            inside = False
        elif inside and a in ('--params-file', '-p', '--param', '-r', '--remap') and i + 1 < len(args):
            out.append(('-p' if a == '--param' else '-r' if a == '--remap' else a, args[i + 1]))
    return out


def node_identity(argv, name: str, namespace: str = '/') -> tuple[str, str]:
    """(name, namespace) of a node created as ``name`` in ``namespace`` after the
    ``-r __node:=`` / ``-r __ns:=`` remappings of ``argv`` (also ``<node>:__node:=``): as
    in rcl, the first rule that applies to the node wins."""
    found: dict[str, str] = {}
    for flag, value in ros_arguments(argv):
        if flag != '-r' or ':=' not in value:
            continue
        source, target = value.split(':=', 1)
        selector, _, key = source.rpartition(':')
        if key in ('__node', '__ns') and key not in found and selector in ('', name):
            found[key] = target
    return found.get('__node', name), found.get('__ns', namespace)


def check_parameter_files(argv) -> str | None:
    """The problem with the first ``--params-file`` that cannot be read or is not a
    parameters file (one line naming it), else None."""
    for flag, path in ros_arguments(argv):
        if flag != '--params-file':
            continue
        try:
            data = read_yaml_mapping(path, 'parameters file')
        except ValueError as exc:
            return str(exc)
        for key, params in _sections(data):
            if not isinstance(params, dict):
                return f'{path}: section {key!r} has no ros__parameters mapping'
    return None


@dataclass(frozen=True)
class Override:
    """A start-up value of one parameter and where it came from (a file or ``-p k:=v``)."""

    value: object
    origin: str


def node_overrides(argv, node_name: str, namespace: str = '/') -> dict[str, Override]:
    """Every parameter value ``argv`` gives the node ``/namespace/node_name``: the matching
    sections of each ``--params-file`` in order, then every ``-p`` (which apply to every
    node of the process and win over files, as in rcl). Unreadable files are skipped
    (``check_parameter_files`` reports them)."""
    fqn = _fqn(node_name, namespace)
    files: dict[str, Override] = {}
    flags: dict[str, Override] = {}
    for flag, value in ros_arguments(argv):
        if flag == '-p' and ':=' in value:
            key, text = value.split(':=', 1)
            flags[key] = Override(parse_parameter_value(text), f'-p {value}')
        elif flag == '--params-file':
            try:
                data = read_yaml_mapping(value, 'parameters file')
            except ValueError:
                continue
            for key, params in _sections(data):
                if isinstance(params, dict) and node_pattern_matches(key, fqn):
                    files.update({k: Override(v, value) for k, v in params.items()})
    return {**files, **flags}


def unknown_sections(argv, known_names) -> list[tuple[str, str]]:
    """(file, key) of every ``--params-file`` section whose node name is neither a wildcard
    nor one of ``known_names`` (a typo such as ``controler_node`` that rcl would ignore)."""
    known = set(known_names)
    out = []
    for flag, value in ros_arguments(argv):
        if flag != '--params-file':
            continue
        try:
            data = read_yaml_mapping(value, 'parameters file')
        except ValueError:
            continue
        for key, _ in _sections(data):
            token = base_name(key)
            if '*' in token or token in known:
                continue
            out.append((value, key))
    return out


# ------------------------------------------------------------------------------ values
def parse_parameter_value(text: str):
    """The typed value of the text after ``:=`` (as rcl reads it): numbers (also ``1e-4``,
    which PyYAML's YAML 1.1 would leave a string), then YAML scalars and lists."""
    stripped = text.strip()
    for kind in (int, float):
        try:
            return kind(stripped)
        except ValueError:
            pass
    try:
        value = yaml.load(text, Loader=RclLoader)
    except yaml.YAMLError:
        return text
    return text if value is None and stripped not in ('null', '~') else value


def format_parameter_value(value) -> str:
    """``value`` as the YAML text of a ``-p name:=value`` argument, typed as rcl reads it:
    bools as true/false, floats always with a decimal point (so they stay doubles),
    strings quoted when they would otherwise read as another type, lists in flow style."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)
        if text in ('inf', '-inf', 'nan'):
            return {'inf': '.inf', '-inf': '-.inf', 'nan': '.nan'}[text]
        if '.' not in text:
            mantissa, _, exponent = text.partition('e')
            text = mantissa + '.0' + ('e' + exponent if exponent else '')
        return text
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_parameter_value(v) for v in value) + ']'
    if isinstance(value, str):
        if (value == '' or not isinstance(parse_parameter_value(value), str)
                or any(c in value for c in ",[]{}#'\"") or value != value.strip()):
            return "'" + value.replace("'", "''") + "'"
        return value
    raise TypeError(f'parameter value {value!r} has unsupported type {type(value).__name__}')
