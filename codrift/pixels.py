"""The pixel-task pipeline: a clear error where MuJoCo cannot render, frame stacking in the evaluation env,
and the random-crop augmentation applied inside the jitted update chunk.

Settings are FQL's for OGBench's visual tasks (seohongpark/fql, commit 719d044; see
`shared/notes/benchmark-facts.md`): 3 stacked frames concatenated on the channel axis, random crops
of an edge-padded image (pad 3) with per-sample offsets, applied to a whole batch with probability
0.5 (FQL draws that coin once per batch), the same offsets for a transition's observation and next
observation. Frame stacking of the *dataset* happens at sampling time
(`codrift.data.dataset.gather_transitions`), so a million 64x64x3 frames are never copied three times.
"""

from __future__ import annotations

import collections
import os
from typing import Callable

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

FRAME_STACK = 3
CROP_PADDING = 3
CROP_PROBABILITY = 0.5

Batch = dict[str, jax.Array]


class RenderingError(RuntimeError):
    """MuJoCo has no working OpenGL backend for pixel observations."""


def check_rendering(env) -> None:
    """Render one observation, turning MuJoCo's OpenGL failures into a message that names the fix."""
    try:
        env.reset(seed=0)
    except Exception as error:  # noqa: BLE001 - MuJoCo raises FatalError, AttributeError, ImportError...
        backend = os.environ.get("MUJOCO_GL", "(unset)")
        raise RenderingError(
            f"MuJoCo could not render pixel observations with MUJOCO_GL={backend} ({type(error).__name__}: "
            f"{error}). Pixel tasks need an offscreen OpenGL backend: set MUJOCO_GL=egl (needs libEGL, e.g. "
            "Mesa's libegl1) or MUJOCO_GL=osmesa (needs libOSMesa and PyOpenGL) before Python starts; "
            "codrift chooses egl itself only if it is imported before mujoco."
        ) from error


class FrameStack(gymnasium.Wrapper):
    """Observations are the last `num_frames` frames concatenated on the channel axis, oldest first;
    after a reset the first frame fills the stack, as the dataset repeats it at episode starts."""

    def __init__(self, env: gymnasium.Env, num_frames: int = FRAME_STACK):
        super().__init__(env)
        if num_frames < 1:
            raise ValueError(f"num_frames must be >= 1, got {num_frames}")
        self.num_frames = num_frames
        self._frames: collections.deque = collections.deque(maxlen=num_frames)
        space = env.observation_space
        self.observation_space = gymnasium.spaces.Box(
            low=np.concatenate([space.low] * num_frames, axis=-1),
            high=np.concatenate([space.high] * num_frames, axis=-1),
            dtype=space.dtype,
        )

    def reset(self, **kwargs):
        frame, info = self.env.reset(**kwargs)
        self._frames.extend([frame] * self.num_frames)
        return np.concatenate(self._frames, axis=-1), info

    def step(self, action):
        frame, reward, terminated, truncated, info = self.env.step(action)
        self._frames.append(frame)
        return np.concatenate(self._frames, axis=-1), reward, terminated, truncated, info


def random_crop(images: jax.Array, offsets: jax.Array, padding: int) -> jax.Array:
    """Crop each (H, W, C) image of `images` (B, H, W, C) at its (row, column) offset in [0, 2 * padding]
    from the edge-padded image: a shift of up to `padding` pixels with the border repeated."""
    height, width, channels = images.shape[-3:]
    padded = jnp.pad(images, ((0, 0), (padding, padding), (padding, padding), (0, 0)), mode="edge")

    def crop(image, offset):
        return jax.lax.dynamic_slice(image, (offset[0], offset[1], 0), (height, width, channels))

    return jax.vmap(crop)(padded, offsets)


def make_random_crop(padding: int = CROP_PADDING, probability: float = CROP_PROBABILITY) -> Callable:
    """augment(batch, key) -> batch: with `probability` (one coin per batch, as FQL), every observation
    and its next observation are cropped at the same per-sample offset; other keys are untouched."""
    if padding < 0 or not 0.0 <= probability <= 1.0:
        raise ValueError(f"need padding >= 0 and probability in [0, 1], got {padding} and {probability}")

    def augment(batch: Batch, key: jax.Array) -> Batch:
        coin_key, offset_key = jax.random.split(key)
        offsets = jax.random.randint(offset_key, (batch["observations"].shape[0], 2), 0, 2 * padding + 1)

        def cropped(pair):
            return tuple(random_crop(images, offsets, padding) for images in pair)

        pair = (batch["observations"], batch["next_observations"])
        observations, next_observations = jax.lax.cond(
            jax.random.uniform(coin_key) < probability, cropped, lambda p: p, pair
        )
        return {**batch, "observations": observations, "next_observations": next_observations}

    return augment
