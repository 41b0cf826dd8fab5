"""elbow_container: several elbow nodes in one process, on one executor.

    ros2 run elbow_bringup elbow_container reference_node fk_node controller_node --ros-args ...

The nodes are the same classes ``ros2 run`` starts one by one, with the same parameters
(per node, from the parameter files' sections) and the same topics over DDS; only the
process is shared. Its own node, ``elbow_container``, holds the process parameters
(executor, real-time scheduling). Which nodes share a process, and why the driver never
does, is docs/performance.md ("Deployments") and docs/safety.md ("Fault semantics").
"""

from __future__ import annotations

import sys

from elbow_common.node_main import run_composed


def _factories():
    from elbow_control.controller_node import ControllerNode
    from elbow_control.reference_node import ReferenceNode
    from elbow_fk.fk_node import FkNode
    from elbow_plant_sim.plant_sim_node import PlantSimNode
    return {c.node_name: c for c in (ReferenceNode, FkNode, ControllerNode, PlantSimNode)}


def main(argv=None):
    argv = list(sys.argv if argv is None else argv)
    end = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    names = argv[1:end]
    factories = _factories()
    unknown = [n for n in names if n not in factories]
    if not names or unknown:
        print(f'elbow_container: error: {"unknown node(s) " + ", ".join(unknown) if unknown else "no node given"}'
              f'; expected some of {", ".join(factories)}', file=sys.stderr)
        raise SystemExit(2)
    if len(set(names)) != len(names):
        print('elbow_container: error: a node is named twice', file=sys.stderr)
        raise SystemExit(2)
    raise SystemExit(run_composed([factories[n] for n in names], argv))


if __name__ == '__main__':
    main()
