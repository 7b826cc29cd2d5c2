"""The FreeMotion network, its diffusion process, sampler and checkpoints (reference §2)."""

from .checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from .config import ModelConfig
from .diffusion import Schedule, cosine_schedule, q_sample, training_loss
from .freemotion import FreeMotion
from .sampler import ddim_sample, ddim_timesteps, guided_denoiser, guided_denoiser_unbatched

__all__ = [
    "Checkpoint",
    "FreeMotion",
    "ModelConfig",
    "Schedule",
    "cosine_schedule",
    "ddim_sample",
    "ddim_timesteps",
    "guided_denoiser",
    "guided_denoiser_unbatched",
    "load_checkpoint",
    "q_sample",
    "save_checkpoint",
    "training_loss",
]
