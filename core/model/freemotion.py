"""FreeMotion = generation module + interaction module (reference §2.1, §2.4).

The generation module is a single-person denoiser. The interaction module, a ControlNet-style
copy of it, also sees the clean condition people; its per-block target features enter the
generation module after every block through zero-initialised D→D linears. So at the start of
stage 2 the model is exactly the stage-1 model, whatever the interaction module holds.

Text: one vector per person, individual embedding + interaction embedding (``text_vector``),
the same sum in both training stages and at inference where an interaction text exists. The
official code trained stage 1 on the individual vector alone and then fed sums (reference §7.4);
building stage-1 vectors with the same sum is the data pipeline's job and is what we recommend.
"""

from __future__ import annotations

import torch
from torch import nn

from .blocks import zero_module
from .config import ModelConfig
from .denoiser import Denoiser
from .diffusion import cosine_schedule, training_loss


class FreeMotion(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.schedule = cosine_schedule(config.diffusion_steps)
        self.generation = Denoiser(config)
        self.interaction = Denoiser(config, output=False)  # its output layer would never be used
        D = config.latent_dim
        self.zero_linear = nn.ModuleList(zero_module(nn.Linear(D, D)) for _ in range(config.num_layers))
        self.generation_frozen = False

    @staticmethod
    def text_vector(individual: torch.Tensor, interaction: torch.Tensor | None = None) -> torch.Tensor:
        """The conditioning vector of one person: c(individual) + c(interaction) (reference §2.2)."""
        return individual if interaction is None else individual + interaction

    def forward(self, x, t, text, mask, cond=None, cond_mask=None) -> torch.Tensor:
        """Predicted x0 [B,T,262] for noisy x [B,T,262] at t [B], given text [B,text_dim], mask [B,T]
        and optionally clean condition people cond [B,P,T,262] with cond_mask [B,P,T].
        Deterministic apart from nn.Dropout: call ``eval()`` before sampling."""
        if cond is None or cond.shape[1] == 0:
            return self.generation(x, t, text, mask)
        features = self.interaction(x, t, text, mask, cond, cond_mask, return_features=True)
        injections = [linear(f) for linear, f in zip(self.zero_linear, features)]
        return self.generation(x, t, text, mask, injections=injections)

    def training_loss(self, batch: dict, stage: int, normalizer, generator=None):
        """(total, terms) of one batch; see ``diffusion.training_loss``."""
        return training_loss(self, self.schedule, batch, stage, normalizer, generator)

    # --- the two training stages -------------------------------------------------------------

    @torch.no_grad()
    def init_interaction_from_generation(self) -> None:
        """Start stage 2: copy the trained generation weights into the interaction module and zero
        the injection linears (a real ControlNet copy; the official code skipped it, §7.1)."""
        source = {k: v for k, v in self.generation.state_dict().items() if not k.startswith("out.")}
        self.interaction.load_state_dict(source, strict=True)
        for linear in self.zero_linear:
            zero_module(linear)

    def stage_modules(self, stage: int) -> list[nn.Module]:
        if stage == 1:
            return [self.generation]
        if stage == 2:
            return [self.interaction, self.zero_linear]
        raise ValueError(f"stage must be 1 or 2, not {stage}")

    def stage_parameters(self, stage: int) -> list[nn.Parameter]:
        """What the optimiser of that stage trains."""
        return [p for m in self.stage_modules(stage) for p in m.parameters()]

    def set_stage(self, stage: int) -> None:
        """requires_grad only on the stage's modules; stage 2 freezes the generation module, which then
        also stays in eval mode (no dropout in a module that is not learning)."""
        trainable = set(map(id, self.stage_parameters(stage)))
        for p in self.parameters():
            p.requires_grad_(id(p) in trainable)
        self.freeze_generation(stage == 2)

    def freeze_generation(self, frozen: bool = True) -> None:
        self.generation_frozen = frozen
        self.generation.requires_grad_(not frozen)
        self.train(self.training)

    def train(self, mode: bool = True):
        super().train(mode)
        if self.generation_frozen:
            self.generation.eval()
        return self
