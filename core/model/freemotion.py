"""FreeMotion = generation module + interaction module (reference §2.1, §2.4).

The generation module is a single-person denoiser. The interaction module, a ControlNet-style
copy of it, also sees the clean condition people; its per-block target features enter the
generation module after every block through zero-initialised D→D linears. So at the start of
stage 2 the model is exactly the stage-1 model, whatever the interaction module holds.

Text: one vector per person, individual embedding + interaction embedding (``text_vector``),
the same sum in both training stages and at inference where an interaction text exists. The
official code trained stage 1 on the individual vector alone and then fed sums (reference §7.4);
building stage-1 vectors with the same sum is the data pipeline's job and is what we recommend.

Optional third module (``config.control_branch``, trained in stage 3): the spatial control branch,
another ControlNet copy of the generation module whose tokens also carry an encoded joint hint
(``implicit.HintBlock``); its per-block features enter the generation module through their own
zero linears, added to the interaction module's where both are active.
"""

from __future__ import annotations

from dataclasses import replace

import torch
from torch import nn

from .blocks import MultiHeadAttention, zero_module
from .config import ModelConfig
from .denoiser import Denoiser
from .diffusion import cosine_schedule, training_loss
from .implicit import HintBlock

SPATIAL_MODULES = ("spatial", "input_hint_block", "spatial_zero_linear")


class FreeMotion(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.schedule = cosine_schedule(config.diffusion_steps)
        self.generation = Denoiser(config)
        self.interaction = Denoiser(config, output=False)  # its output layer would never be used
        D = config.latent_dim
        self.zero_linear = nn.ModuleList(zero_module(nn.Linear(D, D)) for _ in range(config.num_layers))
        if config.control_branch:  # names after the official remnants (reference §3.1)
            self.spatial = Denoiser(config, output=False)
            self.input_hint_block = HintBlock(D)
            self.spatial_zero_linear = nn.ModuleList(
                zero_module(nn.Linear(D, D)) for _ in range(config.num_layers)
            )
        self.frozen: tuple[str, ...] = ()  # modules that stay in eval mode while training

    @property
    def has_control_branch(self) -> bool:
        return self.config.control_branch

    @property
    def generation_frozen(self) -> bool:
        return "generation" in self.frozen

    @staticmethod
    def text_vector(individual: torch.Tensor, interaction: torch.Tensor | None = None) -> torch.Tensor:
        """The conditioning vector of one person: c(individual) + c(interaction) (reference §2.2)."""
        return individual if interaction is None else individual + interaction

    def forward(
        self,
        x,
        t,
        text,
        mask,
        cond=None,
        cond_mask=None,
        hint=None,
        hint_mask=None,
        gate_hints=True,
        individual=None,
    ) -> torch.Tensor:
        """Predicted x0 [B,T,262] for noisy x [B,T,262] at t [B], given text [B,text_dim], mask [B,T],
        optionally clean condition people cond [B,P,T,262] with cond_mask [B,P,T], and optionally a
        spatial hint [B,T,66] with hint_mask [B,T,66] (``implicit``; needs the control branch).
        A sample whose hint_mask has nothing controlled gets exactly the result without a hint
        (``gate_hints=False``, for training only, runs the branch on it anyway).
        Deterministic apart from nn.Dropout: call ``eval()`` before sampling."""
        injections = None
        if cond is not None and cond.shape[1] > 0:
            features = self.interaction(x, t, text, mask, cond, cond_mask, return_features=True)
            injections = [linear(f) for linear, f in zip(self.zero_linear, features)]
        if hint_mask is not None:
            spatial = self.spatial_injections(x, t, text, mask, hint, hint_mask, gate_hints)
            if spatial is not None:
                injections = spatial if injections is None else [a + b for a, b in zip(injections, spatial)]
        own = text if individual is None else individual
        return self.generation(x, t, own, mask, injections=injections)

    def spatial_injections(self, x, t, text, mask, hint, hint_mask, gate=True):
        """The control branch's per-block additions [[B,N,D]] (per token) (None when no sample is controlled).
        The branch sees the same noisy target, timestep and text as the generation module, and the
        encoded hint on the token features of its controlled frames; it never sees condition people."""
        if not self.has_control_branch:
            raise ValueError("this checkpoint has no spatial control branch (config.control_branch)")
        hint_mask = hint_mask.bool() & mask.bool()[..., None]
        active = hint_mask.flatten(1).any(1)  # [B]
        if gate and not active.any():
            return None
        encoded = self.input_hint_block(hint.to(x.dtype), hint_mask)
        features = self.spatial(x, t, text, mask, return_features=True, hint_features=encoded)
        injections = [linear(f) for linear, f in zip(self.spatial_zero_linear, features)]
        if gate:
            on = active.to(x.dtype)[:, None, None]
            injections = [i * on for i in injections]
        return injections

    def training_loss(self, batch: dict, stage: int, normalizer, generator=None):
        """(total, terms) of one batch; see ``diffusion.training_loss``."""
        return training_loss(self, self.schedule, batch, stage, normalizer, generator)

    # --- the training stages -----------------------------------------------------------------

    @torch.no_grad()
    def init_interaction_from_generation(self) -> None:
        """Start stage 2: copy the trained generation weights into the interaction module and zero
        the injection linears (a real ControlNet copy; the official code skipped it, §7.1)."""
        source = {k: v for k, v in self.generation.state_dict().items() if not k.startswith("out.")}
        self.interaction.load_state_dict(source, strict=True)
        for linear in self.zero_linear:
            zero_module(linear)

    @torch.no_grad()
    def init_spatial_from_generation(self) -> None:
        """Start stage 3: the control branch becomes a copy of the trained generation module, and its
        zero linears and the hint encoder's last layer are zero, so the model is unchanged."""
        source = {k: v for k, v in self.generation.state_dict().items() if not k.startswith("out.")}
        self.spatial.load_state_dict(source, strict=True)
        for linear in self.spatial_zero_linear:
            zero_module(linear)
        zero_module(self.input_hint_block.layers[-1])

    def with_control_branch(self) -> FreeMotion:
        """This model plus a fresh control branch copied from its generation module (a new model;
        a model that already has a branch is returned as it is)."""
        if self.has_control_branch:
            return self
        model = FreeMotion(replace(self.config, control_branch=True)).to(next(self.parameters()).device)
        missing, unexpected = model.load_state_dict(self.state_dict(), strict=False)
        if unexpected or any(k.split(".")[0] not in SPATIAL_MODULES for k in missing):
            raise RuntimeError(f"cannot extend the model: missing {missing}, unexpected {unexpected}")
        model.init_spatial_from_generation()
        return model.train(self.training)

    def without_control_branch(self) -> FreeMotion:
        """This model without its control branch (a new model; one without a branch is returned
        as it is): stage 1 continued from a merged checkpoint trains the generation module alone."""
        if not self.has_control_branch:
            return self
        model = FreeMotion(replace(self.config, control_branch=False)).to(next(self.parameters()).device)
        model.load_state_dict(
            {k: v for k, v in self.state_dict().items() if k.split(".")[0] not in SPATIAL_MODULES}
        )
        return model.train(self.training)

    def stage_modules(self, stage: int | str) -> list[nn.Module]:
        if stage == "distill":  # a guidance-distilled student: everything but a control branch
            return [self.generation, self.interaction, self.zero_linear]
        if stage == 1:
            return [self.generation]
        if stage == 2:
            return [self.interaction, self.zero_linear]
        if stage == 3:
            if not self.has_control_branch:
                raise ValueError("stage 3 trains the control branch, which this model does not have")
            return [getattr(self, name) for name in SPATIAL_MODULES]
        raise ValueError(f"stage must be 1, 2 or 3, not {stage}")

    def stage_parameters(self, stage: int) -> list[nn.Parameter]:
        """What the optimiser of that stage trains."""
        return [p for m in self.stage_modules(stage) for p in m.parameters()]

    def set_stage(self, stage: int) -> None:
        """requires_grad only on the stage's modules. Stage 2 freezes the generation module, stage 3
        also the interaction module; frozen modules stay in eval mode (no dropout in a module that
        is not learning)."""
        trainable = set(map(id, self.stage_parameters(stage)))
        for p in self.parameters():
            p.requires_grad_(id(p) in trainable)
        self.frozen = {2: ("generation",), 3: ("generation", "interaction", "zero_linear")}.get(stage, ())
        self.train(self.training)

    def set_dropout(self, rate: float) -> None:
        """Every dropout of the model (feed-forward and attention) at ``rate``, kept in the config
        so the checkpoint says what it was trained with: continuing a model that under-fits (its
        validation loss still falls) without dropout gives it its full capacity."""
        if not 0.0 <= rate < 1.0:
            raise ValueError(f"dropout must be in [0, 1), not {rate}")
        self.config = replace(self.config, dropout=rate)
        for m in self.modules():
            if isinstance(m, nn.Dropout):
                m.p = rate
            elif isinstance(m, MultiHeadAttention):
                m.dropout = rate

    def freeze_generation(self, frozen: bool = True) -> None:
        rest = tuple(m for m in self.frozen if m != "generation")
        self.frozen = ("generation", *rest) if frozen else rest
        self.generation.requires_grad_(not frozen)
        self.train(self.training)

    def train(self, mode: bool = True):
        super().train(mode)
        for name in self.frozen:
            getattr(self, name).eval()
        return self
