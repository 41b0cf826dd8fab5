"""Neural forward kinematics at run time: ONNX model, metadata, numpy cross-check.

A model is an ONNX file (input ``lengths`` [N, 2] float64 m, output ``angles``
[N, 2] float64 rad, (theta, phi); normalisation inside the graph) with a JSON
metadata file beside it (same stem, ``.json``) written by ``elbow_fk.training``.
No torch and no ROS here: onnxruntime and numpy only (``onnx`` for NumpyNetwork).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

DEFAULT_MODEL = Path(__file__).parent / 'models' / 'fk_cascade30_zscore.onnx'
ACCURATE_MODEL = Path(__file__).parent / 'models' / 'fk_cascade_accurate.onnx'
INPUT_NAME, OUTPUT_NAME = 'lengths', 'angles'
_REQUIRED_META = ('geometry', 'architecture', 'preprocessing', 'model_sha256')


class ModelError(ValueError):
    """A model file or its metadata is missing, unreadable, or breaks the contract."""


def metadata_path(model_path) -> Path:
    return Path(model_path).with_suffix('.json')


def _read_model(model_path) -> bytes:
    path = Path(model_path)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise ModelError(f'{path}: model file not found') from None
    except OSError as exc:
        raise ModelError(f'{path}: cannot read model file ({exc.strerror})') from None


def load_metadata(model_path=DEFAULT_MODEL) -> dict:
    """The metadata dict written beside ``model_path`` at training time."""
    path = metadata_path(model_path)
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise ModelError(f'{path}: metadata file not found (expected beside the model)') from None
    except OSError as exc:
        raise ModelError(f'{path}: cannot read metadata file ({exc.strerror})') from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelError(f'{path}: metadata is not valid JSON ({str(exc).splitlines()[0]})') from None
    if not isinstance(meta, dict):
        raise ModelError(f'{path}: metadata must be a JSON object')
    missing = [k for k in _REQUIRED_META if k not in meta]
    if missing:
        raise ModelError(f'{path}: metadata lacks {", ".join(missing)}')
    return meta


def _check_metadata(path: Path, blob: bytes, meta: dict, geometry) -> None:
    if hashlib.sha256(blob).hexdigest() != meta['model_sha256']:
        raise ModelError(f'{path}: model file does not match its metadata (sha256 differs; '
                         f'truncated, modified, or metadata from another model)')
    if geometry is not None and not geometry.matches(meta['geometry']):
        raise ModelError(f'{path}: trained for a different geometry than '
                         f'{getattr(geometry, "source", "the one given")}; retrain with train_network')


def _as_lengths(lengths) -> np.ndarray:
    arr = np.asarray(lengths, dtype=np.float64)
    if arr.ndim not in (1, 2) or arr.shape[-1] != 2:
        raise ValueError(f'lengths must have shape (2,) or (N, 2); got {arr.shape}')
    return arr


class OnnxForwardKinematics:
    """Neural FK with onnxruntime: ``fk(lengths) -> angles`` (theta, phi) [rad].

    ``lengths`` (2,) returns (2,); (N, 2) returns (N, 2); always a new float64 array.
    (2,) and (1, 2) take the single-pose path (about 6 us here: fk_decisions).
    One InferenceSession, ``threads`` intra/inter-op threads, sequential execution.
    The single-pose path reuses bound input/output buffers (no per-call allocation
    inside onnxruntime). Inputs are not range-checked: outside ``input_range`` the
    network extrapolates (``in_range`` tells). Pass ``geometry`` to refuse a model
    trained for another mechanism.
    """

    def __init__(self, model_path=DEFAULT_MODEL, threads: int = 1, geometry=None):
        import onnxruntime as ort

        self.path = Path(model_path)
        blob = _read_model(self.path)
        self.metadata = load_metadata(self.path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = int(threads)
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.log_severity_level = 3
        try:
            self._session = ort.InferenceSession(blob, opts, providers=['CPUExecutionProvider'])
        except Exception as exc:  # onnxruntime raises several unrelated types
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ModelError(f'{self.path}: not a loadable ONNX model ({first[:200]})') from None
        self._check_contract()
        _check_metadata(self.path, blob, self.metadata, geometry)
        rng = self.metadata.get('input_range_m')
        self.input_range = (np.array(rng['min']), np.array(rng['max'])) if rng else None
        # single-pose fast path: bound, reused buffers
        self._in1 = np.zeros((1, 2), np.float64)
        self._out1 = np.zeros((1, 2), np.float64)
        self._binding = self._session.io_binding()
        self._binding.bind_ortvalue_input(INPUT_NAME, ort.OrtValue.ortvalue_from_numpy(self._in1))
        self._binding.bind_ortvalue_output(OUTPUT_NAME, ort.OrtValue.ortvalue_from_numpy(self._out1))
        # The same two buffers as flat doubles: fk_node's 1 kHz call writes and reads them
        # through the buffer protocol, not numpy's indexing (docs/performance.md: after the
        # 1 ms idle between samples numpy's code runs from cold caches, ~15 us a call).
        self._in_pair = memoryview(self._in1).cast('B').cast('d')
        self._out_pair = memoryview(self._out1).cast('B').cast('d')
        self._run_bound = self._session.run_with_iobinding
        self._run = self._session.run
        self._out_names = [OUTPUT_NAME]
        self(np.mean(self.input_range, 0) if self.input_range else np.zeros(2))  # warm up

    def _check_contract(self):
        ins, outs = self._session.get_inputs(), self._session.get_outputs()
        desc = lambda vs: ', '.join(f'{v.name} {v.type} {v.shape}' for v in vs)  # noqa: E731
        ok = (len(ins) == 1 and len(outs) == 1 and ins[0].name == INPUT_NAME
              and outs[0].name == OUTPUT_NAME and ins[0].type == 'tensor(double)'
              and outs[0].type == 'tensor(double)' and len(ins[0].shape) == 2
              and ins[0].shape[1] == 2 and len(outs[0].shape) == 2 and outs[0].shape[1] == 2)
        if not ok:
            raise ModelError(f'{self.path}: wrong contract: inputs [{desc(ins)}], outputs '
                             f'[{desc(outs)}]; expected lengths double [N, 2] -> angles double [N, 2]')

    def __call__(self, lengths) -> np.ndarray:
        arr = np.asarray(lengths, dtype=np.float64)
        shape = arr.shape
        if shape == (2,):  # single pose: bound buffers, no allocation inside onnxruntime
            self._in1[0] = arr
            self._run_bound(self._binding)
            return self._out1[0].copy()
        if shape == (1, 2):
            self._in1[:] = arr
            self._run_bound(self._binding)
            return self._out1.copy()
        arr = _as_lengths(arr)
        if arr.shape[0] == 0:
            return np.empty((0, 2))
        return self._run(self._out_names, {INPUT_NAME: np.ascontiguousarray(arr)})[0]

    def pose(self, l1: float, l2: float) -> tuple[float, float]:
        """(theta, phi) [rad] for one pose in plain floats: the bound-buffer path without
        the array wrapping of ``__call__`` (fk_node's 1 kHz call)."""
        in_pair, out_pair = self._in_pair, self._out_pair
        in_pair[0] = l1
        in_pair[1] = l2
        self._run_bound(self._binding)
        return out_pair[0], out_pair[1]

    def in_range(self, lengths, margin: float = 0.0) -> np.ndarray:
        """True where ``lengths`` lie within the training data's elongation range (+ margin m)."""
        arr = _as_lengths(lengths)
        lo, hi = self.input_range
        return np.all((arr >= lo - margin) & (arr <= hi + margin), axis=-1)


class NumpyNetwork:
    """The same network in plain numpy, weights read from the ONNX initialisers.

    Same call signature as OnnxForwardKinematics; for cross-checks and speed comparison.
    """

    def __init__(self, model_path=DEFAULT_MODEL, geometry=None):
        import onnx
        from onnx import numpy_helper

        self.path = Path(model_path)
        blob = _read_model(self.path)
        self.metadata = load_metadata(self.path)
        try:
            model = onnx.load_from_string(blob)
            weights = {i.name: numpy_helper.to_array(i).astype(np.float64)
                       for i in model.graph.initializer}
        except Exception as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ModelError(f'{self.path}: not a readable ONNX model ({first[:200]})') from None
        need = ('in_offset', 'in_gain', 'W1', 'b1', 'W2', 'b2', 'out_scale', 'out_offset')
        missing = [k for k in need if k not in weights]
        if missing:
            raise ModelError(f'{self.path}: not an elbow_fk network (no {", ".join(missing)})')
        _check_metadata(self.path, blob, self.metadata, geometry)
        self.cascade = self.metadata['architecture']['type'] == 'cascade'
        for k in need:
            setattr(self, k, weights[k])
        self._w1t, self._w2t = self.W1.T.copy(), self.W2.T.copy()

    def __call__(self, lengths) -> np.ndarray:
        arr = _as_lengths(lengths)
        xn = (arr - self.in_offset) * self.in_gain
        h = np.tanh(xn @ self._w1t + self.b1)
        if self.cascade:
            h = np.concatenate([h, xn], axis=-1)
        return (h @ self._w2t + self.b2) * self.out_scale + self.out_offset

    def pose(self, l1: float, l2: float) -> tuple[float, float]:
        """(theta, phi) [rad] for one pose in plain floats (same as ``OnnxForwardKinematics``)."""
        theta, phi = self(np.array([l1, l2])).tolist()
        return theta, phi
