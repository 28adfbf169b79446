"""Observation encoders for pixel tasks, applied before an agent's MLP heads.

`impala_small` follows the encoder FQL uses on OGBench's visual tasks (IMPALA-style: per stage a
3x3 conv, 3x3 max-pool with stride 2 and one residual block; channels 16, 32, 32; then a dense
layer of 512). The architecture is from Espeholt et al. 2018 as configured by FQL; the code is ours.
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class _ResidualBlock(nn.Module):
    channels: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        y = nn.Conv(self.channels, (3, 3))(nn.relu(x))
        y = nn.Conv(self.channels, (3, 3))(nn.relu(y))
        return x + y


class ImpalaEncoder(nn.Module):
    """uint8 or float images (..., H, W, C) -> features (..., output_dim)."""

    stage_channels: Sequence[int] = (16, 32, 32)
    blocks_per_stage: int = 1
    output_dim: int = 512
    layer_norm: bool = True

    @nn.compact
    def __call__(self, images: jax.Array) -> jax.Array:
        batch_shape = images.shape[:-3]
        x = images.reshape((-1, *images.shape[-3:])).astype(jnp.float32) / 255.0
        for channels in self.stage_channels:
            x = nn.Conv(channels, (3, 3))(x)
            x = nn.max_pool(x, (3, 3), strides=(2, 2), padding="SAME")
            for _ in range(self.blocks_per_stage):
                x = _ResidualBlock(channels)(x)
        x = nn.relu(x).reshape((x.shape[0], -1))
        if self.layer_norm:
            x = nn.LayerNorm()(x)
        x = nn.gelu(nn.Dense(self.output_dim)(x))
        return x.reshape((*batch_shape, self.output_dim))


ENCODERS = {"impala_small": ImpalaEncoder}


def make_encoder(name: str | None) -> nn.Module | None:
    """The encoder registered as `name`; None (state-based tasks) gives no encoder."""
    if name is None:
        return None
    if name not in ENCODERS:
        raise ValueError(f"unknown encoder {name!r}; choose one of {sorted(ENCODERS)} or none for state observations")
    return ENCODERS[name]()
