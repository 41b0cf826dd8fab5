"""Broken and poor models for the self-test tests, made from the shipped one by editing its
ONNX initialisers (no torch needed): each with a metadata file whose sha256 matches, so
only the self-test can tell."""

from __future__ import annotations

import hashlib
import json

import numpy as np

from elbow_fk import network


def write_model(directory, kind: str):
    """``kind``: 'nan' (every output NaN), 'four_neurons' (the shipped network cut to its
    first 4 hidden neurons, metadata honest about its error), 'lying_metadata' (the shipped
    network, metadata claiming a worst grid error of 0.01 deg)."""
    import onnx
    from onnx import numpy_helper

    model = onnx.load(str(network.DEFAULT_MODEL))
    meta = json.loads(network.metadata_path(network.DEFAULT_MODEL).read_text())
    weights = {i.name: numpy_helper.to_array(i).copy() for i in model.graph.initializer}
    hidden = weights['W1'].shape[0]
    if kind == 'nan':
        weights['out_offset'] = np.full_like(weights['out_offset'], np.nan)
    elif kind == 'four_neurons':
        keep = list(range(4)) + list(range(hidden, weights['W2'].shape[1]))  # + cascade inputs
        weights['W1'], weights['b1'] = weights['W1'][:4], weights['b1'][:4]
        weights['W2'] = weights['W2'][:, keep]
        meta['architecture'] = dict(meta['architecture'], hidden=4)
    elif kind != 'lying_metadata':
        raise ValueError(kind)
    for init in model.graph.initializer:
        init.CopyFrom(numpy_helper.from_array(np.ascontiguousarray(weights[init.name]), init.name))
    path = directory / f'{kind}.onnx'
    blob = model.SerializeToString()
    path.write_bytes(blob)
    meta['model_file'], meta['model_sha256'] = path.name, hashlib.sha256(blob).hexdigest()
    if kind == 'four_neurons':  # honest metadata: what this model really does on the grid
        from elbow_fk.kinematics import Geometry, inverse_kinematics, workspace_grid
        geom = Geometry.from_yaml()
        poses = workspace_grid(geom)
        import onnxruntime
        session = onnxruntime.InferenceSession(blob, providers=['CPUExecutionProvider'])
        out = session.run(None, {'lengths': inverse_kinematics(geom, poses[:, 0], poses[:, 1])})[0]
        meta['accuracy_grid'] = dict(meta['accuracy_grid'],
                                     max_abs_error_deg=float(np.degrees(np.abs(out - poses)).max()))
        meta.pop('accuracy_offgrid')
    if kind == 'lying_metadata':
        meta['accuracy_grid'] = dict(meta['accuracy_grid'], max_abs_error_deg=0.01)
    network.metadata_path(path).write_text(json.dumps(meta))
    return path
