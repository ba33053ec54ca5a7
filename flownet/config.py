"""Typed configuration of the dense-flow network and its training (StrictModel schemas).

Every constant of the model and of the paper's training objective lives here; presets are
``configs/flownet/<name>.yaml`` (``kitti``: the paper's sizes; ``cpu-small``: what a 2-core
CPU trains in about an hour), and the presets of finished experiments, kept to rebuild their
results, ``configs/flownet/experiments/<name>.yaml`` (found by the plain name too). Derived
shape constants (feature grid size, metres per cell) are properties, computed in one place
and passed to the modules as plain values.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from sequences.config import CONFIG_ROOT, StrictModel, load_config, resolve_preset
from sequences.errors import ConfigError

# The ResNet18 trunk cut after layer2 has stride 8 (conv1 2, maxpool 2, layer2 2).
ENCODER_STRIDE = 8
# Bump when a change makes old checkpoints unusable (parameter names or meaning).
MODEL_VERSION = 1
# ModelConfig.feature_centre_px of the checkpoints trained before it existed (see there).
LEGACY_FEATURE_CENTRE_PX = 3.5


def grid_centre(sat_size_px: int, n: int, feature_centre_px: float) -> float:
    """Coordinate of the patch centre, pixel ``(S-1)/2``, on an ``n``-grid of the ``S``-pixel
    patch: the pixel grid (``n == S``) has its pixel centres at integers; on a coarser grid of
    step ``S/n``, cell 0 is centred on pixel ``feature_centre_px``."""
    S = int(sat_size_px)
    if n == S:
        return (S - 1) / 2.0
    return ((S - 1) / 2.0 - float(feature_centre_px)) / (S / n)


class ModelConfig(StrictModel):
    """Sizes of the network. Images: ground ``ground_width_px x ground_height_px``; satellite
    ``sat_size_px`` square at ``m_per_px``."""

    ground_width_px: int = Field(gt=0, multiple_of=8)
    ground_height_px: int = Field(gt=0, multiple_of=8)
    sat_size_px: int = Field(gt=0, multiple_of=8)
    m_per_px: float = Field(gt=0.0)
    feature_dim: int = Field(gt=0)  # channels after the stride-1 stage (paper: 256)
    hidden_dim: int = Field(gt=0)  # ConvGRU state channels
    context_dim: int = Field(gt=0)  # context features fed to every GRU step
    motion_dim: int = Field(gt=2)  # motion-encoder output channels (includes the 2 flow channels)
    corr_levels: int = Field(default=4, ge=1)
    corr_radius: int = Field(default=4, ge=1)
    iters: int = Field(gt=0)  # GRU iterations at inference
    refine_res_blocks: int = Field(default=1, ge=0)
    min_depth_m: float = Field(default=1.0, gt=0.0)  # BEV cells nearer than this are not seen
    # Ground camera: a pinhole with K, or a north-aligned equirectangular panorama (VIGOR; K
    # unused). The default keeps the hash of every pinhole checkpoint (defaults are not hashed).
    camera_model: Literal["pinhole", "panorama"] = "pinhole"
    # Cost switches (the paper: both True). With upsample_every_iter False only the last
    # iteration's flow is convex-upsampled (earlier ones are supervised at 1/8); with
    # pose_from_full_res False every Procrustes solve uses the 1/8 cells, not the pixels.
    upsample_every_iter: bool = True
    pose_from_full_res: bool = True
    # Start the flow at the soft-argmax of the level-0 correlation instead of zero (not in the
    # paper, which starts at zero): the GRU then refines a global match. No extra parameters.
    init_flow_from_correlation: bool = False
    # The paper's ablation switches.
    use_ground_projection: bool = True
    use_refine_block: bool = True
    use_confidence: bool = True
    pretrained_resnet_path: str | None = None  # local ImageNet state_dict; never downloaded
    # Input pixel on which feature cell 0 is centred (cell i at ENCODER_STRIDE * i + this), in
    # both images. torchvision's ResNet18 centres every convolution and pooling window
    # (padding (k-1)/2), so its 1/8 cells sit at 8 i: 0.0, checked from the layers by
    # tests/test_flownet_geometry.py. The default 3.5 treats a cell as the mean of its 8 x 8
    # pixels, which it is not: the first checkpoints were trained so (the default keeps their
    # hash and their meaning), and their encoders had to learn a 3.5 px shift of both views.
    feature_centre_px: float = Field(default=LEGACY_FEATURE_CENTRE_PX, ge=0.0, lt=ENCODER_STRIDE)
    # Blocks. The defaults are the light network the shipped cpu-small weights were trained
    # as; kitti.yaml picks those of the authors' code (docs/flownet.md, "The paper's
    # configuration against the official network"). refine_block styles the refine and the
    # context blocks alike (flownet/refine.py), with refine_res_blocks residual blocks each.
    refine_block: Literal["light", "raft"] = "light"
    encoder_tail_blocks: int = Field(default=1, ge=1)  # BasicBlocks 128 -> feature_dim
    gru: Literal["conv3x3", "sep1x5"] = "conv3x3"  # one 3x3 ConvGRU, or RAFT's 1x5 + 5x1
    # Motion encoder widths, correlation path (1x1, 3x3) and flow path (7x7, 3x3); None:
    # (max(2 motion_dim, 32), motion_dim) and (motion_dim // 2, motion_dim // 4).
    motion_corr_dims: tuple[int, int] | None = None
    motion_flow_dims: tuple[int, int] | None = None
    flow_head_dim: int | None = Field(default=None, gt=0)  # hidden channels; None: hidden_dim
    conf_head_dims: tuple[int, ...] | None = None  # hidden widths; None: (hidden_dim // 2,)

    @model_validator(mode="before")
    @classmethod
    def _dims_lists(cls, data):
        # YAML gives lists; strict mode wants tuples.
        if isinstance(data, dict):
            data = {
                k: tuple(v) if k.endswith("_dims") and isinstance(v, list) else v
                for k, v in data.items()
            }
        return data

    @model_validator(mode="after")
    def _dims_positive(self):
        for name in ("motion_corr_dims", "motion_flow_dims", "conf_head_dims"):
            dims = getattr(self, name)
            if dims is not None and (not dims or min(dims) <= 0):
                raise ValueError(f"{name} must be positive channel counts, got {list(dims)}")
        return self

    @property
    def motion_corr_widths(self) -> tuple[int, int]:
        m = self.motion_dim
        return self.motion_corr_dims or (max(2 * m, 32), m)

    @property
    def motion_flow_widths(self) -> tuple[int, int]:
        m = self.motion_dim
        return self.motion_flow_dims or (m // 2, m // 4)

    @property
    def flow_head_width(self) -> int:
        return self.flow_head_dim or self.hidden_dim

    @property
    def conf_head_widths(self) -> tuple[int, ...]:
        return self.conf_head_dims or (self.hidden_dim // 2,)

    @property
    def grid_cells(self) -> int:
        """BEV grid = satellite feature grid, cells per side."""
        return self.sat_size_px // ENCODER_STRIDE

    @property
    def m_per_cell(self) -> float:
        return self.m_per_px * ENCODER_STRIDE

    @property
    def grid_centre_cells(self) -> float:
        """Cell coordinate of the patch centre (the prior; the camera in the BEV)."""
        return grid_centre(self.sat_size_px, self.grid_cells, self.feature_centre_px)

    @property
    def corr_channels(self) -> int:
        return self.corr_levels * (2 * self.corr_radius + 1) ** 2


class TrainConfig(StrictModel):
    """The paper's objective and schedule; every constant explicit."""

    batch_size: int = Field(gt=0)
    lr: float = Field(gt=0.0)  # paper: 2e-5
    lr_final: float | None = Field(default=None, gt=0.0)  # cosine decay to this (None: constant)
    beta1: float = 0.9
    beta2: float = 0.999
    weight_decay: float = Field(default=0.0, ge=0.0)
    epochs: int = Field(gt=0)  # paper: 25
    epoch_size: int | None = Field(default=None, gt=0)  # samples per epoch; None = whole split
    train_iters: int = Field(gt=0)  # GRU iterations during training
    gamma: float = Field(default=0.8, gt=0.0, le=1.0)  # weight of iteration i: gamma^(N-1-i)
    switch_epoch: int = Field(ge=0)  # paper: 15 (kappa 200 -> 20, beta 1 -> 10)
    kappa_initial: float = Field(gt=0.0)
    kappa_final: float = Field(gt=0.0)
    alpha: float = Field(ge=0.0)  # confidence-loss weight (paper: 100)
    beta_initial: float = Field(ge=0.0)
    beta_final: float = Field(ge=0.0)
    yaw_loss_per_deg: float = Field(default=1.0, ge=0.0)  # position loss: metres + this * degrees
    # Cross-entropy on the level-0 correlation (not in the paper; 0 disables): see losses.py.
    corr_ce_weight: float = Field(default=0.0, ge=0.0)
    use_matching_loss: bool = True
    use_position_loss: bool = True
    use_confidence_loss: bool = True
    grad_clip: float = Field(default=1.0, gt=0.0)
    # Augmentation (flownet/augment.py; not in the paper): share of batch items mirrored left to
    # right, and the half-width of the brightness/contrast/channel-gain jitter (0 disables).
    augment_mirror_prob: float = Field(default=0.0, ge=0.0, le=1.0)
    augment_photometric: float = Field(default=0.0, ge=0.0, lt=1.0)
    # Panoramas only: each training panorama rolled by a random heading in +- this (degrees),
    # so that the network recovers yaw offsets up to it; a heading search with N hypotheses
    # (`satfuse eval --orientation unknown`) leaves offsets up to 180/N. Val stays aligned.
    rotation_range_deg: float = Field(default=0.0, ge=0.0, le=180.0)
    # Curriculum of the prior noise: (epoch, fraction of the full +-20 m / +-10 deg range);
    # the last entry whose epoch <= current epoch applies.
    noise_curriculum: list[tuple[float, float]] = Field(default_factory=lambda: [(0.0, 1.0)])
    # Train everything but the ground encoder (kept at the --init weights, batch-norm statistics
    # included): a refinement stage that reuses the first stage's ground features at inference.
    freeze_ground_encoder: bool = False
    seed: int = 0
    # Data loading (LOADER_FIELDS: not hashed, they change how fast the batches come, never
    # which): worker processes preparing batches, pinned host memory for asynchronous copies
    # to a GPU (ignored on the CPU), workers kept alive between passes over the data, and
    # batches each worker keeps ready (``satfuse train --workers`` etc. override them).
    num_workers: int = Field(default=0, ge=0)
    pin_memory: bool = True
    persistent_workers: bool = True
    prefetch_factor: int = Field(default=2, ge=1)
    checkpoint_every_steps: int = Field(default=200, gt=0)
    val_every_epochs: int = Field(default=1, gt=0)
    val_samples: int = Field(default=128, gt=0)

    @model_validator(mode="before")
    @classmethod
    def _curriculum_lists(cls, data):
        # YAML gives lists; strict mode wants tuples.
        if isinstance(data, dict) and isinstance(data.get("noise_curriculum"), list):
            data = dict(data)
            data["noise_curriculum"] = [tuple(x) for x in data["noise_curriculum"]]
        return data


class FlownetConfig(StrictModel):
    """One preset: the model and how it is trained."""

    name: str
    model: ModelConfig
    train: TrainConfig

    @model_validator(mode="after")
    def _rotation_needs_panorama(self):
        if self.train.rotation_range_deg and self.model.camera_model != "panorama":
            raise ValueError(
                "train.rotation_range_deg rolls panoramas; model.camera_model is pinhole"
            )
        return self


PRESET_DIR = CONFIG_ROOT / "flownet"
#: Presets of finished experiments (configs/flownet/experiments/README.md): a plain name that is
#: not a preset of PRESET_DIR is looked up here, so their documented commands keep working.
EXPERIMENT_DIR = PRESET_DIR / "experiments"


def resolve_flownet_preset(name_or_path: str | Path) -> Path:
    """The YAML file of a preset: ``configs/flownet/<name>.yaml``, else
    ``configs/flownet/experiments/<name>.yaml`` (``experiments/<name>`` also works), or an
    explicit YAML path. One-line :class:`ConfigError` naming the known presets otherwise."""
    p = Path(name_or_path)
    if p.suffix in {".yaml", ".yml"} or p.exists():
        return resolve_preset(p, "flownet")
    for directory in (PRESET_DIR, EXPERIMENT_DIR):
        candidate = directory / f"{name_or_path}.yaml"
        if candidate.is_file():
            return candidate
    known = sorted(q.stem for q in PRESET_DIR.glob("*.yaml"))
    experiments = sorted(q.stem for q in EXPERIMENT_DIR.glob("*.yaml"))
    raise ConfigError(
        f"unknown flownet preset '{name_or_path}' (known: {', '.join(known)}; "
        f"experiments: {', '.join(experiments)})"
    )


def load_flownet_config(name_or_path) -> FlownetConfig:
    return load_config(resolve_flownet_preset(name_or_path), FlownetConfig)


def _hash(d: dict) -> str:
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def model_config_hash(cfg: ModelConfig) -> str:
    """A short stable hash of the model's shape-defining values (not of local paths).

    Values equal to their defaults are left out, so adding a new option whose default keeps
    the old behaviour does not orphan existing checkpoints."""
    d = cfg.model_dump(mode="json", exclude_defaults=True)
    d.pop("pretrained_resnet_path", None)
    return _hash(d)


#: TrainConfig fields of the data loader: a run resumes with other values of them.
LOADER_FIELDS = ("num_workers", "pin_memory", "persistent_workers", "prefetch_factor")


def config_hash(cfg: FlownetConfig) -> str:
    """Hash of the whole preset (model + training, not the data loader's settings): resume
    refuses a different one."""
    d = cfg.model_dump(mode="json", exclude_defaults=True)
    d.get("model", {}).pop("pretrained_resnet_path", None)
    for key in LOADER_FIELDS:
        d.get("train", {}).pop(key, None)
    return _hash(d)


def tiny_config(**model_overrides) -> FlownetConfig:
    """A very small preset for tests and debugging (64 px satellite, 8x8 grid, 16 channels)."""
    model = dict(
        ground_width_px=96,
        ground_height_px=32,
        sat_size_px=64,
        m_per_px=0.8,
        feature_dim=16,
        hidden_dim=16,
        context_dim=16,
        motion_dim=16,
        corr_levels=3,
        corr_radius=2,
        iters=3,
        upsample_every_iter=False,
        pose_from_full_res=False,
    )
    model.update(model_overrides)
    train = dict(
        batch_size=2,
        lr=1e-3,
        epochs=1,
        train_iters=3,
        switch_epoch=1,
        kappa_initial=200.0,
        kappa_final=20.0,
        alpha=100.0,
        beta_initial=1.0,
        beta_final=10.0,
        corr_ce_weight=10.0,
        checkpoint_every_steps=2,
        val_samples=4,
        epoch_size=8,
    )
    return FlownetConfig(name="tiny", model=ModelConfig(**model), train=TrainConfig(**train))
