"""The frame-dependent stages of a streaming frame on ONNX Runtime (ROS-free, optional).

Once the cache holds every step's encoding, what a frame still computes is small dense work over
many operators: the relative-pose temporal pooling of every predicted agent (its T cached steps)
and the head (mode expansion, mode attention, anchor-oriented decoder with its MLP-Mixer, the
kinematic prior). In eager PyTorch on a CPU core most of that time is per-operator dispatch and
layout copies, not arithmetic; ONNX Runtime runs the same graph with fused operators and far
less overhead per call (measured in ``docs/bench_nodes_streaming.md``).

:class:`OnnxStages` exports those two stages of an in-memory model to ONNX once (in memory, no
file: the weights are the checkpoint's, the graph the model's own code, traced) and runs them
with ONNX Runtime; the scene interaction between them (k-nearest neighbours, whose shape logic
depends on the agent count) stays in PyTorch. Same weights, same math: the outputs equal the
PyTorch stages to float32 rounding (~1e-5 m, ``test_streaming.py``).

:class:`TorchStages` is the same interface on plain PyTorch (the default when onnxruntime is not
installed, or when the export fails: the reason is kept in ``problem``).
"""
from __future__ import annotations

import io
import warnings

import numpy as np
import torch

BACKENDS = ('torch', 'onnxruntime')


class TorchStages:
    """pooled(kv, rel, valid) -> (A, hidden); decode(h, pos, valid, heading) -> outputs dict."""

    name = 'torch'

    def __init__(self, model):
        self.model = model
        self.enc = model.encoders[0]

    def pooled(self, kv, rel, valid):
        return self.enc.pooled(kv, rel, valid)

    def decode(self, h, pos, valid, heading):
        return self.model.decode(h, pos, valid, heading)


class _Pooling(torch.nn.Module):
    def __init__(self, enc):
        super().__init__()
        self.enc = enc

    def forward(self, kv, rel, valid):
        return self.enc.pooled(kv, rel, valid)


class _Head(torch.nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, h, pos, valid, heading):
        out = self.model.decode(h, pos, valid, heading)
        return out['loc'], out['scale'], out['logits'], out['anchors']


HEAD_OUTPUTS = ('loc', 'scale', 'logits', 'anchors')


def _export(module, args, input_names, output_names, dynamic) -> bytes:
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')      # tracer warnings about Python-side shape logic
        torch.onnx.export(module, args, buf, input_names=list(input_names),
                          output_names=list(output_names), dynamic_axes=dynamic,
                          opset_version=17, dynamo=False)
    return buf.getvalue()


class OnnxStages(TorchStages):
    """The pooling and the head of ``model`` (eval mode) on ONNX Runtime, ``num_threads``
    intra-op threads that sleep when idle (no spinning: the node shares its machine)."""

    name = 'onnxruntime'

    def __init__(self, model, num_threads: int = 1):
        super().__init__(model)
        import onnxruntime as ort
        cfg = model.cfg
        a, t, heads = 3, cfg.history_steps, cfg.num_heads
        c = cfg.step_dim // heads
        with torch.inference_mode(False), torch.no_grad():
            pool = _export(_Pooling(self.enc).eval(),
                           (torch.randn(a, t, 2, heads, c), torch.randn(a, t, 5),
                            torch.ones(a, t, dtype=torch.bool)),
                           ('kv', 'rel', 'valid'), ('h',),
                           {'kv': {0: 'a'}, 'rel': {0: 'a'}, 'valid': {0: 'a'}, 'h': {0: 'a'}})
            head = _export(_Head(model).eval(),
                           (torch.randn(1, a, cfg.hidden_dim), torch.randn(1, 1, a, t, 2),
                            torch.ones(1, 1, a, t, dtype=torch.bool), torch.zeros(1, a)),
                           ('h', 'pos', 'valid', 'heading'), HEAD_OUTPUTS,
                           {'h': {1: 'a'}, 'pos': {2: 'a'}, 'valid': {2: 'a'},
                            'heading': {1: 'a'}, **{k: {1: 'a'} for k in HEAD_OUTPUTS}})
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = max(1, int(num_threads))
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.add_session_config_entry('session.intra_op.allow_spinning', '0')
        providers = ['CPUExecutionProvider']
        self._pool = ort.InferenceSession(pool, opts, providers=providers)
        self._head = ort.InferenceSession(head, opts, providers=providers)
        # the exporter drops inputs a config does not use (no kinematic prior: pos, valid)
        self._head_inputs = {i.name for i in self._head.get_inputs()}

    @staticmethod
    def _np(x: torch.Tensor) -> np.ndarray:
        return np.ascontiguousarray(x.detach().cpu().numpy())

    def pooled(self, kv, rel, valid):
        if not len(valid):
            return super().pooled(kv, rel, valid)
        (h,) = self._pool.run(None, {'kv': self._np(kv), 'rel': self._np(rel),
                                     'valid': self._np(valid)})
        return torch.from_numpy(h)

    def decode(self, h, pos, valid, heading):
        if not h.shape[1]:
            return super().decode(h, pos, valid, heading)
        feeds = {'h': h, 'pos': pos, 'valid': valid, 'heading': heading}
        outs = self._head.run(None, {k: self._np(v) for k, v in feeds.items()
                                     if k in self._head_inputs})
        return {k: torch.from_numpy(v) for k, v in zip(HEAD_OUTPUTS, outs)}


def make_stages(model, backend: str = 'onnxruntime', num_threads: int = 1):
    """(stages, problem): the requested backend, or PyTorch with the reason it could not be."""
    if backend not in BACKENDS:
        raise ValueError(f'backend must be one of {BACKENDS}, got {backend!r}')
    if backend == 'torch':
        return TorchStages(model), ''
    try:
        return OnnxStages(model, num_threads), ''
    except ImportError as exc:
        return TorchStages(model), f'onnxruntime not available ({exc}): PyTorch stages'
    except Exception as exc:  # noqa: BLE001 - an export failure falls back, reported
        return TorchStages(model), f'ONNX export failed ({type(exc).__name__}: {exc}): ' \
                                   'PyTorch stages'
