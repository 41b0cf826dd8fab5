"""Training of the neural forward kinematics (paper Section 4.1), torch side.

One tansig hidden layer, linear output, feed-forward or cascade-forward (the output
layer also weights the network input, like MATLAB's ``cascadeforwardnet``), trained
with Levenberg-Marquardt in the manner of MATLAB's ``trainlm`` on the paper's data
set: the 12,831 poses of the 1-degree workspace grid, inputs the IK elongations,
targets (theta, phi), randomly split 60/20/20.

Pre-processing (none / zscore / mapminmax) is applied to inputs and targets; the
MSE that is minimised and reported is computed on the normalised outputs. The
network is exported as an ONNX graph (float64, input ``lengths`` [N, 2] m, output
``angles`` [N, 2] rad, normalisation inside) with a JSON metadata file beside it.

torch is imported here and in ``study.py`` only; the runtime (``network.py``)
needs onnxruntime and numpy alone.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from elbow_fk.kinematics import Geometry, check_workspace, inverse_kinematics, workspace_grid

TYPES = ('feedforward', 'cascade')
PREPROCESS = ('none', 'zscore', 'mapminmax')
DTYPE = torch.float64
OPSET = 17
# Seed of the shipped fk_cascade30_zscore model: of seeds 0-19 of this recipe (network_study
# --hidden 30 --columns cascade:zscore) it has the lowest worst error on the 1-degree grid,
# 0.229 deg (median 0.416, max 0.652 deg; docs/forward_kinematics.md).
SHIPPED_SEED = 5


# ----------------------------------------------------------------------------- data

@dataclass(frozen=True)
class Scaling:
    """Affine pre-processing ``xn = (x - offset) * gain`` per column, and its inverse."""

    method: str
    offset: np.ndarray
    gain: np.ndarray

    @classmethod
    def fit(cls, method: str, data: np.ndarray) -> Scaling:
        data = np.asarray(data, float)
        if method == 'zscore':  # MATLAB mapstd: mean 0, standard deviation 1 (N-1)
            offset, gain = data.mean(0), 1.0 / data.std(0, ddof=1)
        elif method == 'mapminmax':  # MATLAB mapminmax: [min, max] -> [-1, 1]
            lo, hi = data.min(0), data.max(0)
            offset, gain = (hi + lo) / 2.0, 2.0 / (hi - lo)
        elif method == 'none':
            offset, gain = np.zeros(data.shape[1]), np.ones(data.shape[1])
        else:
            raise ValueError(f'unknown pre-processing {method!r}; choose one of {PREPROCESS}')
        return cls(method, offset, gain)

    def apply(self, x):
        return (x - self.offset) * self.gain

    def invert(self, xn):
        return xn / self.gain + self.offset

    def to_dict(self) -> dict:
        return {'method': self.method, 'offset': self.offset.tolist(), 'gain': self.gain.tolist()}


@dataclass
class DataSet:
    poses: np.ndarray  # (N, 2) theta, phi [rad]
    lengths: np.ndarray  # (N, 2) l1, l2 [m]
    train: np.ndarray  # index arrays
    val: np.ndarray
    test: np.ndarray
    step_deg: float
    seed: int


def make_dataset(geom: Geometry, seed: int = 0, step_deg: float = 1.0,
                 fractions=(0.6, 0.2, 0.2)) -> DataSet:
    """The paper's data set: the workspace grid, its IK elongations, a seeded random split."""
    poses = workspace_grid(geom, np.radians(step_deg))
    lengths = inverse_kinematics(geom, poses[:, 0], poses[:, 1])
    n = len(poses)
    order = np.random.default_rng(seed).permutation(n)
    n_train = int(round(fractions[0] * n))
    n_val = int(round(fractions[1] * n))
    return DataSet(poses, lengths, np.sort(order[:n_train]),
                   np.sort(order[n_train:n_train + n_val]), np.sort(order[n_train + n_val:]),
                   float(step_deg), int(seed))


def offgrid_poses(geom: Geometry, step_deg: float = 1.0) -> np.ndarray:
    """Poses half a step off the training grid in both angles (never seen in training)."""
    step = np.radians(step_deg)
    t = np.arange(geom.theta_limits[0] + step / 2, geom.theta_limits[1], step)
    p = np.arange(geom.phi_limits[0] + step / 2, geom.phi_limits[1], step)
    tt, pp = np.meshgrid(t, p, indexing='ij')
    return np.stack([tt.ravel(), pp.ravel()], -1)


# -------------------------------------------------------------------------- network

@dataclass(frozen=True)
class Architecture:
    kind: str  # 'cascade' | 'feedforward'
    hidden: int
    n_in: int = 2
    n_out: int = 2

    def __post_init__(self):
        if self.kind not in TYPES:
            raise ValueError(f'unknown network type {self.kind!r}; choose one of {TYPES}')
        if self.hidden < 1:
            raise ValueError(f'hidden must be >= 1; got {self.hidden}')

    @property
    def sizes(self) -> dict:
        h, i, o = self.hidden, self.n_in, self.n_out
        s = {'W1': (h, i), 'b1': (h,), 'W2': (o, h), 'b2': (o,)}
        if self.kind == 'cascade':
            s['Wi'] = (o, i)  # input -> output weights
        return s

    @property
    def n_params(self) -> int:
        return sum(math.prod(v) for v in self.sizes.values())

    def unpack(self, p: torch.Tensor) -> dict:
        out, k = {}, 0
        for name, shape in self.sizes.items():
            n = math.prod(shape)
            out[name] = p[k:k + n].reshape(shape)
            k += n
        return out

    def pack(self, parts: dict) -> torch.Tensor:
        return torch.cat([torch.as_tensor(np.array(parts[n], dtype=np.float64)).reshape(-1)
                          for n in self.sizes])

    def forward(self, p: torch.Tensor, xn: torch.Tensor) -> torch.Tensor:
        """Normalised outputs (N, n_out) for normalised inputs (N, n_in)."""
        w = self.unpack(p)
        y = torch.tanh(xn @ w['W1'].T + w['b1']) @ w['W2'].T + w['b2']
        if self.kind == 'cascade':
            y = y + xn @ w['Wi'].T
        return y

    def jacobian(self, p: torch.Tensor, xn: torch.Tensor) -> torch.Tensor:
        """d(outputs)/d(params), shape (N * n_out, n_params), rows ordered (sample, output)."""
        w = self.unpack(p)
        n, (h, i, o) = xn.shape[0], (self.hidden, self.n_in, self.n_out)
        hid = torch.tanh(xn @ w['W1'].T + w['b1'])  # (N, H)
        dact = (1.0 - hid * hid)[:, None, :] * w['W2'][None, :, :]  # (N, O, H) d y_k / d a_j
        eye = torch.eye(o, dtype=xn.dtype)
        blocks = [
            (dact[:, :, :, None] * xn[:, None, None, :]).reshape(n, o, h * i),  # W1
            dact,  # b1
            (eye[None, :, :, None] * hid[:, None, None, :]).reshape(n, o, o * h),  # W2
            eye.expand(n, o, o),  # b2
        ]
        if self.kind == 'cascade':
            blocks.append((eye[None, :, :, None] * xn[:, None, None, :]).reshape(n, o, o * i))
        return torch.cat(blocks, -1).reshape(n * o, -1)

    def _permutation(self) -> torch.Tensor:
        """Parameter index -> index in the block layout used by ``normal_equations``."""
        h, i, o = self.hidden, self.n_in, self.n_out
        m = h + 1 + (i if self.kind == 'cascade' else 0)
        u = (i + 1) * h
        perm = [a * h + j for j in range(h) for a in range(i)]  # W1[j, a]
        perm += [i * h + j for j in range(h)]  # b1[j]
        perm += [u + k * m + j for k in range(o) for j in range(h)]  # W2[k, j]
        perm += [u + k * m + h for k in range(o)]  # b2[k]
        if self.kind == 'cascade':
            perm += [u + k * m + h + 1 + a for k in range(o) for a in range(i)]  # Wi[k, a]
        return torch.tensor(perm)

    def normal_equations(self, p: torch.Tensor, xn: torch.Tensor, tn: torch.Tensor):
        """(J^T J, J^T r, r) for residuals r = outputs - targets, without forming J.

        Uses the network's structure: the hidden-layer columns of J for output k are
        W2[k, j] (1 - h_j^2) [x, 1], the output-layer columns are [h, 1, (x)] on the
        rows of that output only. Several times cheaper than ``jacobian`` + matmul;
        the tests check it against ``jacobian``.
        """
        w = self.unpack(p)
        n, h = xn.shape[0], self.hidden
        hid = torch.tanh(xn @ w['W1'].T + w['b1'])
        parts = [hid, torch.ones(n, 1, dtype=xn.dtype)]
        if self.kind == 'cascade':
            parts.append(xn)
        z = torch.cat(parts, 1)  # (N, m): what the output layer weights
        out_w = torch.cat([w['W2'], w['b2'][:, None]] + ([w['Wi']] if self.kind == 'cascade' else []), 1)
        r = z @ out_w.T - tn  # (N, O)
        xt = torch.cat([xn, torch.ones(n, 1, dtype=xn.dtype)], 1)  # (N, I+1)
        d = 1.0 - hid * hid
        dd = (xt[:, :, None] * d[:, None, :]).reshape(n, -1)  # (N, (I+1)H), index a*H + j
        w2 = w['W2']  # (O, H)
        reps = xt.shape[1]
        uu = (dd.T @ dd) * (w2.T @ w2).repeat(reps, reps)
        dz = dd.T @ z  # ((I+1)H, m)
        zz = z.T @ z
        ue = (dd * (r @ w2).repeat(1, reps)).sum(0)
        o, m = self.n_out, z.shape[1]
        size = uu.shape[0] + o * m
        g = torch.zeros(size, size, dtype=xn.dtype)
        e = torch.empty(size, dtype=xn.dtype)
        nu = uu.shape[0]
        g[:nu, :nu] = uu
        e[:nu] = ue
        w2rep = w2.repeat(1, reps)  # (O, (I+1)H)
        for k in range(o):
            sl = slice(nu + k * m, nu + (k + 1) * m)
            uv = dz * w2rep[k][:, None]
            g[:nu, sl] = uv
            g[sl, :nu] = uv.T
            g[sl, sl] = zz
            e[sl] = z.T @ r[:, k]
        perm = self._permutation()
        return g[perm][:, perm], e[perm], r


def nguyen_widrow(arch: Architecture, rng: np.random.Generator, in_min, in_max) -> torch.Tensor:
    """Initial parameters in the manner of MATLAB ``initnw``.

    Hidden (tansig) layer: Nguyen-Widrow, magnitude 0.7 H^(1/R), biases spread over
    the active region [-2, 2], scaled to the (processed) input range. Output (purelin)
    layer and cascade input weights: uniform in [-1, 1].
    """
    h, r = arch.hidden, arch.n_in
    mag = 0.7 * h ** (1.0 / r)
    direction = rng.uniform(-1.0, 1.0, (h, r))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    w = mag * direction
    b = mag * np.linspace(-1.0, 1.0, h) * np.sign(w[:, 0]) if h > 1 else np.zeros(h)
    w, b = 2.0 * w, 2.0 * b  # net input [-1, 1] -> tansig active region [-2, 2]
    in_min, in_max = np.asarray(in_min, float), np.asarray(in_max, float)
    scale = 2.0 / (in_max - in_min)  # input range -> [-1, 1]
    shift = 1.0 - in_max * scale
    b = w @ shift + b
    w = w * scale[None, :]
    parts = {'W1': w, 'b1': b,
             'W2': rng.uniform(-1, 1, (arch.n_out, h)), 'b2': rng.uniform(-1, 1, arch.n_out)}
    if arch.kind == 'cascade':
        parts['Wi'] = rng.uniform(-1, 1, (arch.n_out, r))
    return arch.pack(parts)


# ------------------------------------------------------------------------ training

@dataclass
class LMConfig:
    """MATLAB ``trainlm`` defaults."""

    epochs: int = 1000
    goal: float = 0.0
    min_grad: float = 1e-7
    max_fail: int = 6  # 0 disables validation stopping
    mu: float = 1e-3
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    show: int = 25  # print every `show` epochs; 0 = quiet


@dataclass
class TrainResult:
    arch: Architecture
    params: torch.Tensor  # best-validation parameters
    x_scaling: Scaling
    y_scaling: Scaling
    epochs: int  # epochs run (MATLAB tr.num_epochs)
    best_epoch: int  # epoch of the returned parameters
    stop_reason: str
    perf: dict  # normalised MSE on train/val/test at best_epoch
    history: list = field(default_factory=list)  # (epoch, train, val, mu)
    seconds: float = 0.0

    def predict(self, lengths) -> np.ndarray:
        """Angles (N, 2) [rad] for elongations (N, 2) [m], evaluated in torch (float64)."""
        xn = torch.as_tensor(self.x_scaling.apply(np.asarray(lengths, float)), dtype=DTYPE)
        with torch.no_grad():
            yn = self.arch.forward(self.params, xn).numpy()
        return self.y_scaling.invert(yn)


def _mse(arch, p, xn, tn):
    r = arch.forward(p, xn) - tn
    return float(torch.mean(r * r))


def train(data: DataSet, kind: str = 'cascade', hidden: int = 30, preprocess: str = 'zscore',
          seed: int = 0, config: LMConfig | None = None, threads: int = 1,
          log=print) -> TrainResult:
    """Levenberg-Marquardt training with validation early stopping (MATLAB ``trainlm``)."""
    torch.set_num_threads(threads)
    cfg = config or LMConfig()
    arch = Architecture(kind, hidden)
    # MATLAB configures the processing functions on the whole data set given to train().
    xs = Scaling.fit(preprocess, data.lengths)
    ys = Scaling.fit(preprocess, data.poses)
    xn_all = xs.apply(data.lengths)
    tn_all = ys.apply(data.poses)
    t = lambda idx, a: torch.as_tensor(a[idx], dtype=DTYPE)  # noqa: E731
    x_tr, t_tr = t(data.train, xn_all), t(data.train, tn_all)
    x_va, t_va = t(data.val, xn_all), t(data.val, tn_all)
    x_te, t_te = t(data.test, xn_all), t(data.test, tn_all)
    has_val = len(data.val) > 0 and cfg.max_fail > 0

    rng = np.random.default_rng(seed)
    p = nguyen_widrow(arch, rng, xn_all.min(0), xn_all.max(0))
    eye = torch.eye(arch.n_params, dtype=DTYPE)
    tstart = time.perf_counter()

    def measures(p):
        jj, je, r = arch.normal_equations(p, x_tr, t_tr)
        return float(torch.mean(r * r)), jj, je, 2.0 * float(torch.linalg.norm(je))

    perf, jj, je, grad = measures(p)
    vperf = _mse(arch, p, x_va, t_va) if len(data.val) else float('nan')
    best = {'p': p.clone(), 'perf': perf, 'vperf': vperf, 'epoch': 0}
    val_fail, mu, epoch = 0, cfg.mu, 0
    history = [(0, perf, vperf, mu)]
    if log and cfg.show:
        log(f'  {kind} {hidden} {preprocess} seed {seed}: {arch.n_params} parameters, '
            f'{len(data.train)}/{len(data.val)}/{len(data.test)} train/val/test poses')
        log(f'  epoch {0:5d}  train {perf:.4e}  val {vperf:.4e}  mu {mu:.1e}')
    while True:
        if perf <= cfg.goal:
            reason = 'performance goal met'
        elif epoch >= cfg.epochs:
            reason = 'maximum epochs reached'
        elif grad <= cfg.min_grad:
            reason = 'minimum gradient reached'
        elif mu >= cfg.mu_max:
            reason = 'maximum mu reached'
        elif has_val and val_fail >= cfg.max_fail:
            reason = 'validation stop'
        else:
            reason = None
        if reason:
            break
        while mu <= cfg.mu_max:  # one LM epoch: raise mu until the step lowers the error
            chol, info = torch.linalg.cholesky_ex(jj + mu * eye)
            if int(info) == 0:
                p2 = p - torch.cholesky_solve(je[:, None], chol)[:, 0]
                perf2 = _mse(arch, p2, x_tr, t_tr)
                if perf2 < perf:
                    p = p2
                    mu = max(mu * cfg.mu_dec, 1e-20)
                    break
            mu *= cfg.mu_inc
        epoch += 1
        perf, jj, je, grad = measures(p)
        vperf = _mse(arch, p, x_va, t_va) if len(data.val) else float('nan')
        history.append((epoch, perf, vperf, mu))
        if has_val:
            if vperf < best['vperf']:
                best, val_fail = {'p': p.clone(), 'perf': perf, 'vperf': vperf, 'epoch': epoch}, 0
            elif vperf > best['vperf']:
                val_fail += 1
        else:
            best = {'p': p.clone(), 'perf': perf, 'vperf': vperf, 'epoch': epoch}
        if log and cfg.show and epoch % cfg.show == 0:
            log(f'  epoch {epoch:5d}  train {perf:.4e}  val {vperf:.4e}  mu {mu:.1e}')
    p = best['p']
    result = TrainResult(
        arch, p, xs, ys, epoch, best['epoch'], reason,
        {'train': _mse(arch, p, x_tr, t_tr),
         'val': _mse(arch, p, x_va, t_va) if len(data.val) else None,
         'test': _mse(arch, p, x_te, t_te) if len(data.test) else None},
        history, time.perf_counter() - tstart)
    if log and cfg.show:
        log(f'  stop at epoch {epoch} ({reason}); best epoch {best["epoch"]}: train '
            f'{result.perf["train"]:.4e}, val {result.perf["val"]:.4e}, test '
            f'{result.perf["test"]:.4e} ({result.seconds:.1f} s)')
    return result


# ---------------------------------------------------------------------- evaluation

def accuracy(predict, geom: Geometry, poses: np.ndarray) -> dict:
    """Absolute angle errors [deg] of ``predict(lengths)`` over ``poses``."""
    lengths = inverse_kinematics(geom, poses[:, 0], poses[:, 1])
    err = np.degrees(np.abs(predict(lengths) - poses))
    worst = int(np.argmax(err.max(1)))
    return {'n_poses': int(len(poses)),
            'max_abs_error_deg': float(err.max()),
            'mean_abs_error_deg': float(err.mean()),
            'max_abs_error_deg_theta_phi': err.max(0).tolist(),
            'mean_abs_error_deg_theta_phi': err.mean(0).tolist(),
            'rms_error_deg': float(np.sqrt(np.mean(err ** 2))),
            'worst_pose_deg': np.degrees(poses[worst]).tolist()}


def raw_mse(result: TrainResult, data: DataSet, idx) -> float:
    """MSE in target units (rad^2), for comparison with MSE on normalised outputs."""
    err = result.predict(data.lengths[idx]) - data.poses[idx]
    return float(np.mean(err ** 2))


# -------------------------------------------------------------------------- export

def onnx_weights(result: TrainResult) -> dict:
    """The initialisers of the exported graph (names used by ``network.NumpyNetwork``)."""
    w = {k: v.detach().numpy().copy() for k, v in result.arch.unpack(result.params).items()}
    w2 = np.concatenate([w['W2'], w['Wi']], 1) if result.arch.kind == 'cascade' else w['W2']
    return {'in_offset': result.x_scaling.offset, 'in_gain': result.x_scaling.gain,
            'W1': w['W1'], 'b1': w['b1'], 'W2': w2, 'b2': w['b2'],
            'out_scale': 1.0 / result.y_scaling.gain, 'out_offset': result.y_scaling.offset}


def build_onnx(result: TrainResult, doc: str = ''):
    """ONNX graph: lengths [N,2] f64 -> normalise -> Gemm/Tanh (-> Concat input) -> Gemm
    -> de-normalise -> angles [N,2] f64."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    w = onnx_weights(result)
    inits = [numpy_helper.from_array(np.ascontiguousarray(v, dtype=np.float64), k)
             for k, v in w.items()]
    nodes = [
        helper.make_node('Sub', ['lengths', 'in_offset'], ['x_centred'], name='normalise_sub'),
        helper.make_node('Mul', ['x_centred', 'in_gain'], ['xn'], name='normalise_mul'),
        helper.make_node('Gemm', ['xn', 'W1', 'b1'], ['hidden_in'], transB=1, name='hidden'),
        helper.make_node('Tanh', ['hidden_in'], ['hidden_out'], name='tansig'),
    ]
    if result.arch.kind == 'cascade':
        nodes.append(helper.make_node('Concat', ['hidden_out', 'xn'], ['output_in'], axis=1,
                                      name='cascade_concat'))
        out_in = 'output_in'
    else:
        out_in = 'hidden_out'
    nodes += [
        helper.make_node('Gemm', [out_in, 'W2', 'b2'], ['yn'], transB=1, name='purelin'),
        helper.make_node('Mul', ['yn', 'out_scale'], ['y_scaled'], name='denormalise_mul'),
        helper.make_node('Add', ['y_scaled', 'out_offset'], ['angles'], name='denormalise_add'),
    ]
    graph = helper.make_graph(
        nodes, 'elbow_fk',
        [helper.make_tensor_value_info('lengths', TensorProto.DOUBLE, ['N', 2])],
        [helper.make_tensor_value_info('angles', TensorProto.DOUBLE, ['N', 2])],
        inits)
    graph.input[0].doc_string = 'piston elongations (l1, l2) [m]'
    graph.output[0].doc_string = 'pose (theta, phi) [rad]'
    model = helper.make_model(graph, producer_name='elbow_fk.training',
                              opset_imports=[helper.make_opsetid('', OPSET)], doc_string=doc)
    model.ir_version = 8
    onnx.checker.check_model(model, full_check=True)
    return model


def export(result: TrainResult, data: DataSet, geom: Geometry, out: str | Path,
           config: LMConfig | None = None, extra: dict | None = None) -> dict:
    """Write ``out`` (.onnx) and the metadata JSON beside it; returns the metadata."""
    import onnx
    import onnxruntime

    out = Path(out)
    if out.suffix != '.onnx':
        raise ValueError(f'{out}: the model file name must end in .onnx')
    out.parent.mkdir(parents=True, exist_ok=True)
    arch = result.arch
    model = build_onnx(result, doc=f'elbow forward kinematics: {arch.kind}-forward, '
                                   f'{arch.hidden} tansig neurons, {result.x_scaling.method}')
    blob = model.SerializeToString()
    # accuracy of the exported graph itself, as the runtime will see it
    opts = onnxruntime.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    sess = onnxruntime.InferenceSession(blob, opts, providers=['CPUExecutionProvider'])
    run = lambda x: sess.run(None, {'lengths': np.asarray(x, np.float64)})[0]  # noqa: E731
    grid = workspace_grid(geom)  # always the paper's 1-degree grid
    cfg = config or LMConfig()
    meta = {
        'format': 'elbow_fk network metadata v1',
        'model_file': out.name,
        'model_sha256': hashlib.sha256(blob).hexdigest(),
        'contract': {'input': 'lengths', 'input_shape': ['N', 2], 'input_units': 'm',
                     'output': 'angles', 'output_shape': ['N', 2], 'output_units': 'rad',
                     'output_order': ['theta', 'phi'], 'dtype': 'float64', 'opset': OPSET},
        'geometry': geom.to_dict(),
        'architecture': {'type': arch.kind, 'hidden': arch.hidden, 'hidden_function': 'tansig',
                         'output_function': 'purelin', 'inputs': arch.n_in,
                         'outputs': arch.n_out, 'parameters': arch.n_params},
        'preprocessing': {'method': result.x_scaling.method,
                          'input': result.x_scaling.to_dict(),
                          'output': result.y_scaling.to_dict()},
        'input_range_m': {'min': data.lengths.min(0).tolist(), 'max': data.lengths.max(0).tolist()},
        'training': {
            'algorithm': 'Levenberg-Marquardt (trainlm)',
            'seed': data.seed, 'init': 'Nguyen-Widrow (initnw)',
            'data': {'grid_step_deg': data.step_deg, 'poses': int(len(data.poses)),
                     'train': int(len(data.train)), 'val': int(len(data.val)),
                     'test': int(len(data.test)), 'split_seed': data.seed},
            'params': {k: getattr(cfg, k) for k in
                       ('epochs', 'goal', 'min_grad', 'max_fail', 'mu', 'mu_dec', 'mu_inc', 'mu_max')},
            'epochs': result.epochs, 'best_epoch': result.best_epoch,
            'stop_reason': result.stop_reason, 'seconds': round(result.seconds, 2),
            'dtype': 'float64'},
        'mse': {'space': 'normalised outputs', **result.perf},
        'mse_rad2': {k: raw_mse(result, data, getattr(data, k)) if len(getattr(data, k)) else None
                     for k in ('train', 'val', 'test')},
        'accuracy_grid': accuracy(run, geom, grid),
        'accuracy_offgrid': accuracy(run, geom, offgrid_poses(geom)),
        'versions': {'torch': torch.__version__, 'onnx': onnx.__version__,
                     'onnxruntime': onnxruntime.__version__, 'numpy': np.__version__},
        'created': _dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds'),
    }
    if extra:
        meta.update(extra)
    out.write_bytes(blob)
    out.with_suffix('.json').write_text(json.dumps(meta, indent=1) + '\n')
    return meta


def load_onnx_result(path: str | Path) -> TrainResult:
    """Rebuild a torch-evaluable network from an exported model and its metadata."""
    import onnx
    from onnx import numpy_helper

    path = Path(path)
    meta = json.loads(path.with_suffix('.json').read_text())
    w = {i.name: numpy_helper.to_array(i) for i in onnx.load(str(path)).graph.initializer}
    a = meta['architecture']
    arch = Architecture(a['type'], a['hidden'])
    parts = {'W1': w['W1'], 'b1': w['b1'], 'W2': w['W2'][:, :arch.hidden], 'b2': w['b2']}
    if arch.kind == 'cascade':
        parts['Wi'] = w['W2'][:, arch.hidden:]
    pre = meta['preprocessing']
    xs = Scaling(pre['method'], w['in_offset'], w['in_gain'])
    ys = Scaling(pre['method'], w['out_offset'], 1.0 / w['out_scale'])
    t = meta['training']
    return TrainResult(arch, arch.pack(parts), xs, ys, t['epochs'], t['best_epoch'],
                       t['stop_reason'], dict(meta['mse']))


# ----------------------------------------------------------------------------- CLI

def main(argv=None) -> int:
    from elbow_fk.network import DEFAULT_MODEL

    ap = argparse.ArgumentParser(
        prog='train_network',
        description='Train the neural forward kinematics with Levenberg-Marquardt and export '
                    'it to ONNX (+ metadata JSON beside it).')
    ap.add_argument('--geometry', help='geometry YAML (default: the shipped data/geometry.yaml)')
    ap.add_argument('--type', choices=TYPES, default='cascade')
    ap.add_argument('--hidden', type=int, default=30, help='tansig neurons (default 30)')
    ap.add_argument('--preprocess', choices=PREPROCESS, default='zscore')
    ap.add_argument('--seed', type=int, default=SHIPPED_SEED,
                    help=f'seed of the split and the init (default {SHIPPED_SEED}: the shipped model)')
    ap.add_argument('--epochs', type=int, default=1000)
    ap.add_argument('--max-fail', type=int, default=6,
                    help='validation failures before stopping; 0 disables early stopping')
    ap.add_argument('--step-deg', type=float, default=1.0, help='grid step of the data set')
    ap.add_argument('--out', default=str(DEFAULT_MODEL), help='output .onnx path')
    ap.add_argument('--show', type=int, default=25, help='print progress every N epochs')
    ap.add_argument('--quiet', action='store_true')
    args = ap.parse_args(argv)

    torch.set_num_threads(1)
    try:
        geom = Geometry.from_yaml(args.geometry)
        check_workspace(geom)
        if not args.out.endswith('.onnx'):
            raise ValueError(f'{args.out}: the model file name must end in .onnx')
        if args.hidden < 1 or args.epochs < 0 or args.max_fail < 0 or args.step_deg <= 0:
            raise ValueError('--hidden must be >= 1, --epochs and --max-fail >= 0, --step-deg > 0')
    except ValueError as exc:
        print(f'train_network: {exc}', file=sys.stderr)
        return 2
    cfg = LMConfig(epochs=args.epochs, max_fail=args.max_fail, show=0 if args.quiet else args.show)
    data = make_dataset(geom, args.seed, args.step_deg)
    result = train(data, args.type, args.hidden, args.preprocess, args.seed, cfg)
    command = ['train_network'] + [a for a in (sys.argv[1:] if argv is None else argv)]
    meta = export(result, data, geom, args.out, cfg, extra={'command': command})
    acc = meta['accuracy_grid']
    print(f'{args.out}: {args.type} {args.hidden} {args.preprocess}, {result.epochs} epochs '
          f'(best {result.best_epoch}, {result.stop_reason}), test MSE {result.perf["test"]:.3e}, '
          f'grid max/mean abs error {acc["max_abs_error_deg"]:.4f}/'
          f'{acc["mean_abs_error_deg"]:.4f} deg')
    return 0


if __name__ == '__main__':
    sys.exit(main())
