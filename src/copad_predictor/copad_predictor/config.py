"""The one configuration object of the CoPAD predictor (model, data pipeline, loss, training).

Every ablation of the paper's Table II is a field here (``fusion``, ``pta``, ``mode_attention``,
``num_anchors``). A copy of the config is stored in every checkpoint; loading a checkpoint whose
config does not fit the code raises :class:`ConfigMismatchError` naming the field(s).

Defaults are documented in ``MODEL.md`` (which of them the paper fixes and which are our choice).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

#: Fusion modes of Table II: vehicle view only, intermediate add / concat, early (Kalman) fusion.
FUSION_MODES = ('none', 'ia', 'ic', 'kf')
#: Anchor steps (1-based future steps) per anchor count; 2 = midpoint + endpoint (the paper).
ANCHOR_STEPS = {0: (), 1: (50,), 2: (25, 50), 3: (17, 33, 50)}


class ConfigMismatchError(ValueError):
    """A stored config does not fit this code (unknown / missing / differing fields)."""

    def __init__(self, message: str, fields_: list[str]):
        super().__init__(message)
        self.fields = list(fields_)


#: Fields added after checkpoints were stored that change only how a model is trained, never
#: what a stored model computes, with the value that reproduces the training before they
#: existed: a stored config without one of them has that value (any other missing field is an
#: error, ``CoPADConfig.from_dict``).
ADDED_TRAINING_FIELDS: dict[str, Any] = {'best_mode_by': 'path', 'endpoint_loss_weight': 0.0,
                                          'turn_loss_weight': 1.0, 'turn_angle_deg': 30.0,
                                          'turn_min_path_m': 5.0, 'map_attr_dropout': 0.0}


@dataclass
class CoPADConfig:
    # ------------------------------------------------------------------ problem size (fixed)
    history_steps: int = 50          # t_h (5 s at 10 Hz)
    future_steps: int = 50           # t_f
    num_modes: int = 6               # F = K

    # ------------------------------------------------------------------ ablation switches
    fusion: str = 'kf'               # 'none' | 'ia' | 'ic' | 'kf'   (Table II "Fusion")
    pta: bool = True                 # past time attention (Table II "PTA")
    mode_attention: bool = True      # Table II "MA"
    num_anchors: int = 2             # 0 | 1 | 2 | 3             (Table II "Anchors")

    # ------------------------------------------------------------------ widths
    hidden_dim: int = 128            # agent / mode / decoder width
    step_dim: int = 128              # per-history-step encoder and PTA width
    edge_dim: int = 32               # width of the edge-attribute embeddings
    num_heads: int = 8
    ffn_ratio: int = 4               # transformer feed-forward expansion
    dropout: float = 0.1

    # ------------------------------------------------------------------ encoder
    num_graph_layers: int = 2        # per-step (agent-agent + agent-lane) graph attention layers
    agent_radius: float = 50.0       # [m] agent-agent edges per step
    lane_radius: float = 50.0        # [m] agent-lane edges per step
    max_agent_neighbors: int = 16    # nearest neighbours kept per agent and step (within radius)
    max_lane_neighbors: int = 32     # lane vectors per agent and step (nearest to it at that step)
    heading_lookback: int = 20       # steps back the per-step motion heading may look (causal)
    pta_kp: int = 10                 # k_p of equations 4-5 (past window length, steps)
    num_pta_layers: int = 2          # stacked PTA layers (receptive field num_pta_layers * k_p)
    num_global_layers: int = 3       # agent-agent graph attention at the last step
    global_radius: float = 100.0     # [m]
    max_global_neighbors: int = 32

    # ------------------------------------------------------------------ modes and decoder
    num_mode_layers: int = 3         # mode attention layers (used when mode_attention)
    decoder_patch: int = 5           # future steps per MLP-Mixer token (future_steps % patch == 0)
    num_mixer_layers: int = 3
    smooth_basis: int = 10           # cubic B-spline control points the trajectories are
                                     # projected on (0 = per-step outputs, no smoothing)
    mixer_token_ratio: int = 2       # token-mixing MLP expansion
    mixer_channel_ratio: int = 2     # channel-mixing MLP expansion
    ic_shared_encoder: bool = False  # ia/ic: one encoder for both views (False = one per view)
    #: Anchors / trajectory as offsets from each agent's constant-velocity future (our choice;
    #: model/kinematic_prior.py). False = offsets from the last observed position (zero prior).
    kinematic_prior: bool = True
    prior_fit_steps: int = 10        # history steps of the prior's velocity fit

    # ------------------------------------------------------------------ loss
    cls_target: str = 'soft'         # 'soft' (softmax(-mode distance), HiVT) | 'hard' (CE best mode)
    #: Which mode is the winner k* (and the distance of the soft target): 'path' = mean L2 over
    #: the valid future steps (HiVT), 'endpoint' = L2 at the last valid future step (LaneGCN;
    #: the minFDE / miss-rate criterion of the evaluation).
    best_mode_by: str = 'path'
    anchor_loss_weight: float = 1.0  # alpha of equation 7
    huber_delta: float = 1.0         # [m] of the anchor Huber loss
    # Ours (0 = the paper's loss): weight of a Huber term (same delta) on the winner mode's final
    # trajectory at its last valid step. minFDE and MR judge only that point, and the Laplace
    # NLL divides its error by the endpoint's scale, the largest of the path (loss.py).
    endpoint_loss_weight: float = 0.0
    #: Ours (1 = every agent counts the same): agents whose true future turns (the direction of
    #: their endpoint in their own frame more than ``turn_angle_deg`` off the heading, having
    #: moved at least ``turn_min_path_m``) weigh this much in every loss term (issue 22 item 4:
    #: turns are a small share of the training agents and most of the misses on real traffic).
    turn_loss_weight: float = 1.0
    turn_angle_deg: float = 30.0
    turn_min_path_m: float = 5.0
    #: Ours (0 = off): probability per training scene that its lanes lose their turn /
    #: intersection labels (data/augment.py; a real map may lack or define them otherwise).
    map_attr_dropout: float = 0.0

    # ------------------------------------------------------------------ data pipeline
    map_radius: float = 50.0         # [m] lane vectors kept within this distance of an agent
    lane_vector_length: float = 4.0  # [m] centerlines are resampled into vectors this long
    max_lane_vectors: int = 600      # nearest vectors to the agents kept
    light_color_index: int = 0       # which colour column is the current state (0 = color_1)
    frame_heading: str = 'auto'      # agent frame: 'auto' (motion, theta if slow) | 'motion' | 'theta'
    min_motion_for_heading: float = 1.0  # [m] displacement needed to trust the motion direction
    target_source: str = 'vehicle'   # regression target: 'vehicle' (official) | 'ground_truth'
    view_alignment: str = 'fusion'   # ia/ic agent alignment: 'fusion' (matching) | 'proximity'
    proximity_gate: float = 4.0      # [m] ia/ic proximity alignment gate
    fusion_config: dict = field(default_factory=dict)   # passed to copad_fusion (kf / alignment)

    # ------------------------------------------------------------------ training
    lr: float = 3e-4
    weight_decay: float = 1e-4
    epochs: int = 64
    batch_size: int = 8              # scenes per step (per process)
    grad_clip: float = 5.0
    num_workers: int = 0

    # ------------------------------------------------------------------ derived
    @property
    def anchor_steps(self) -> tuple[int, ...]:
        """1-based future steps of the anchors (``ANCHOR_STEPS`` scaled to ``future_steps``)."""
        steps = ANCHOR_STEPS[self.num_anchors]
        if self.future_steps == 50:
            return steps
        return tuple(max(1, round(s * self.future_steps / 50)) for s in steps)

    @property
    def num_views(self) -> int:
        return 2 if self.fusion in ('ia', 'ic') else 1

    def validate(self) -> 'CoPADConfig':
        errors = []
        if self.fusion not in FUSION_MODES:
            errors.append(f'fusion={self.fusion!r} (one of {FUSION_MODES})')
        if self.num_anchors not in ANCHOR_STEPS:
            errors.append(f'num_anchors={self.num_anchors} (one of {sorted(ANCHOR_STEPS)})')
        if not 0.0 <= self.map_attr_dropout <= 1.0:
            errors.append(f'map_attr_dropout={self.map_attr_dropout!r} (0..1)')
        if not self.turn_loss_weight > 0:
            errors.append(f'turn_loss_weight={self.turn_loss_weight!r} (> 0)')
        if self.cls_target not in ('soft', 'hard'):
            errors.append(f"cls_target={self.cls_target!r} ('soft' or 'hard')")
        if self.best_mode_by not in ('path', 'endpoint'):
            errors.append(f"best_mode_by={self.best_mode_by!r} ('path' or 'endpoint')")
        if self.target_source not in ('vehicle', 'ground_truth'):
            errors.append(f"target_source={self.target_source!r} ('vehicle' or 'ground_truth')")
        if self.frame_heading not in ('auto', 'motion', 'theta'):
            errors.append(f'frame_heading={self.frame_heading!r}')
        if self.view_alignment not in ('fusion', 'proximity'):
            errors.append(f'view_alignment={self.view_alignment!r}')
        if self.future_steps % self.decoder_patch:
            errors.append(f'decoder_patch={self.decoder_patch} must divide future_steps')
        for name in ('hidden_dim', 'step_dim'):
            if getattr(self, name) % self.num_heads:
                errors.append(f'{name}={getattr(self, name)} not divisible by num_heads')
        if self.heading_lookback < 1:
            errors.append(f'heading_lookback={self.heading_lookback} must be >= 1')
        if self.smooth_basis and not 4 <= self.smooth_basis <= self.future_steps:
            errors.append(f'smooth_basis={self.smooth_basis}: 0 or 4..future_steps')
        if not 1 <= self.pta_kp < self.history_steps:
            errors.append(f'pta_kp={self.pta_kp} must be in [1, history_steps)')
        if errors:
            raise ValueError('invalid CoPAD config: ' + '; '.join(errors))
        return self

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, strict: bool = True) -> 'CoPADConfig':
        """Build from a dict. ``strict``: unknown keys raise ConfigMismatchError naming them;
        missing keys keep their default only when not strict (a stored checkpoint config must
        name every field of the code, except those of ``ADDED_TRAINING_FIELDS``)."""
        known = set(cls.field_names())
        unknown = sorted(set(data) - known)
        data = {**{k: v for k, v in ADDED_TRAINING_FIELDS.items() if k not in data}, **data}
        missing = sorted(known - set(data))
        problems = []
        if unknown:
            problems.append('fields unknown to this code: ' + ', '.join(unknown))
        if strict and missing:
            problems.append('fields missing from the stored config: ' + ', '.join(missing))
        if problems:
            raise ConfigMismatchError('config does not match the code: ' + '; '.join(problems),
                                      unknown + (missing if strict else []))
        kwargs = {}
        for f in fields(cls):
            if f.name in data:
                kwargs[f.name] = _coerce(f, data[f.name])
        return cls(**kwargs).validate()

    def replace(self, **changes) -> 'CoPADConfig':
        return dataclasses.replace(self, **changes).validate()

    def diff(self, other: 'CoPADConfig') -> list[str]:
        """Names of the fields whose values differ."""
        return [f.name for f in fields(self) if getattr(self, f.name) != getattr(other, f.name)]

    def with_overrides(self, overrides: list[str] | dict[str, Any]) -> 'CoPADConfig':
        """Apply ``key=value`` strings (YAML-parsed values) or a dict; unknown keys raise."""
        import yaml
        if isinstance(overrides, dict):
            items = list(overrides.items())
        else:
            items = []
            for item in overrides:
                if '=' not in item:
                    raise ValueError(f'--set expects key=value, got {item!r}')
                k, v = item.split('=', 1)
                items.append((k.strip(), yaml.safe_load(v)))
        known = {f.name: f for f in fields(self)}
        changes = {}
        for k, v in items:
            if k not in known:
                raise ConfigMismatchError(f'unknown config field {k!r}', [k])
            changes[k] = _coerce(known[k], v)
        return self.replace(**changes)

    def save_yaml(self, path: str | Path) -> None:
        import yaml
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False), encoding='utf-8')

    @classmethod
    def load_yaml(cls, path: str | Path) -> 'CoPADConfig':
        """A YAML file may name any subset of fields (the rest keep their defaults)."""
        import yaml
        data = yaml.safe_load(Path(path).read_text(encoding='utf-8')) or {}
        return cls.from_dict(data, strict=False)


def _coerce(f: dataclasses.Field, value):
    """Coerce YAML / CLI values to the field's declared type (int given for float etc.)."""
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    if isinstance(default, bool):
        if isinstance(value, str):
            if value.lower() in ('true', '1', 'yes', 'on'):
                return True
            if value.lower() in ('false', '0', 'no', 'off'):
                return False
            raise ValueError(f'{f.name}: expected a boolean, got {value!r}')
        return bool(value)
    if isinstance(default, int):
        if isinstance(value, float) and not value.is_integer():
            raise ValueError(f'{f.name}: expected an integer, got {value!r}')
        return int(value)
    if isinstance(default, float):
        return float(value)
    if isinstance(default, str):
        return str(value)
    if isinstance(default, dict):
        if not isinstance(value, dict):
            raise ValueError(f'{f.name}: expected a mapping, got {value!r}')
        return dict(value)
    return value


def tiny_config(**changes) -> CoPADConfig:
    """A very small model for unit tests and smoke runs (same structure, small widths)."""
    base = dict(hidden_dim=16, step_dim=16, edge_dim=8, num_heads=2, ffn_ratio=2,
                num_graph_layers=1, num_pta_layers=1, pta_kp=4, num_global_layers=1,
                num_mode_layers=1, num_mixer_layers=1, max_agent_neighbors=4,
                max_lane_neighbors=4, max_global_neighbors=8, dropout=0.0, batch_size=2)
    base.update(changes)
    return CoPADConfig(**base).validate()
