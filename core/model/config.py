"""The one object that fully describes a FreeMotion model: architecture, diffusion and loss settings.

A checkpoint's JSON carries ``ModelConfig.to_dict()``; building ``FreeMotion(ModelConfig.from_dict(d))``
gives a model whose state dict matches the weights stored beside it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace

from ..strict_config import strict_fields

# Reference §2.8; "simple" is the masked MSE on normalised features.
DEFAULT_LOSS_WEIGHTS = {
    "simple": 1.0,
    "vel": 30.0,
    "bone": 10.0,
    "foot": 30.0,
    "dm": 3.0,
    "ja": 3.0,
    "ro": 0.01,
    # Stage 3 only: squared error of the prediction on the hinted coordinates (normalised), at every
    # timestep. 0 is OmniControl's recipe (the hint is learnt through the plain losses alone).
    "hint": 0.0,
    # Predicted foot speed where the data's foot is down (its contact channels): the planted-foot
    # loss of MDM (Tevet et al. 2023) rather than InterGen's, which counts only feet the prediction
    # already holds still and so never sees a slide. 0 is the paper's recipe.
    "contact": 0.0,
}

# Fields that change the shapes of the weights (a checkpoint cannot be loaded into another value).
ARCHITECTURE_FIELDS = (
    "input_dim",
    "latent_dim",
    "num_layers",
    "num_heads",
    "ff_size",
    "text_dim",
    "frames_per_token",
)

# Fields added after checkpoints were first written: a config without them means their default
# (checkpoints of that time had no control branch). Every other field must still be present.
LATER_FIELDS = ("control_branch", "hint_drop", "frames_per_token")


@dataclass
class ModelConfig:
    input_dim: int = 262
    latent_dim: int = 256
    num_layers: int = 4
    num_heads: int = 4
    ff_size: int = 512
    dropout: float = 0.1
    text_dim: int = 384  # MiniLM sentence embedding (the paper's CLIP gives 768)
    max_len: int = 1000  # rows of the sinusoidal table: covers frames and diffusion indices
    diffusion_steps: int = 1000
    t_bar: int = 700  # geometric losses only for t <= t_bar
    cfg_scale: float = 3.5
    text_drop: float = 0.1  # training only: text vector -> 0, per sample
    cond_drop: float = 0.1  # training only: a condition person hidden, per sample and person
    loss_weights: dict = field(default_factory=lambda: dict(DEFAULT_LOSS_WEIGHTS))
    # Implicit spatial control (reference §3.4): a trained ControlNet branch fed with joint hints.
    # Off, the state dict is exactly that of a model without it.
    control_branch: bool = False
    hint_drop: float = 0.1  # stage 3 training only: a sample's hint emptied, per sample
    # Token layout: each transformer token holds this many consecutive frames (1 = one token a
    # frame, the paper's layout). 2 halves the tokens, so attention costs a quarter and the rest
    # half; the network still reads and predicts every frame.
    frames_per_token: int = 1

    def __post_init__(self):
        if self.latent_dim % self.num_heads:
            raise ValueError(f"latent_dim {self.latent_dim} is not divisible by num_heads {self.num_heads}")
        if self.max_len < self.diffusion_steps:
            raise ValueError(f"max_len {self.max_len} must cover diffusion_steps {self.diffusion_steps}")
        unknown = set(self.loss_weights) - set(DEFAULT_LOSS_WEIGHTS)
        if unknown:
            raise ValueError(f"unknown loss weights: {sorted(unknown)}")
        self.loss_weights = {**DEFAULT_LOSS_WEIGHTS, **self.loss_weights}
        if not (isinstance(self.frames_per_token, int) and 1 <= self.frames_per_token <= 8):
            raise ValueError(f"frames_per_token {self.frames_per_token} must be an integer in 1..8")
        if not 0.0 <= self.hint_drop <= 1.0:
            raise ValueError(f"hint_drop {self.hint_drop} is not a probability")

    @classmethod
    def paper(cls, **overrides) -> ModelConfig:
        """The published size (reference §2.11): 8 blocks, d=1024, 8 heads, FFN 2048."""
        return replace(cls(latent_dim=1024, num_layers=8, num_heads=8, ff_size=2048), **overrides)

    @classmethod
    def small(cls, **overrides) -> ModelConfig:
        """The CPU default: trainable in about an hour on a laptop-class CPU."""
        return replace(cls(), **overrides)

    @classmethod
    def tiny(cls, **overrides) -> ModelConfig:
        """For tests only."""
        return replace(cls(latent_dim=32, num_layers=2, num_heads=2, ff_size=64, text_dim=16), **overrides)

    def to_dict(self) -> dict:
        """Later fields at their defaults are left out, so a model without a control branch writes
        the same config as before they existed (and code of that time can still read it)."""
        d = asdict(self)
        defaults = {f.name: f.default for f in fields(self)}
        return {k: v for k, v in d.items() if k not in LATER_FIELDS or v != defaults[k]}

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        """Strict: every field must be present and no other, so a config of another version is caught;
        only the ``LATER_FIELDS`` may be missing (older checkpoints), and then take their defaults."""
        d = strict_fields(cls, d, "model config", later=LATER_FIELDS)
        return cls(**{k: (dict(v) if k == "loss_weights" else v) for k, v in d.items()})
