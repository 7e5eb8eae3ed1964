"""Crop augmentation with the matching action transforms (issue 17: a lever to measure, not to assume).

A crop is the top-down view around the grasp centre (x, y), row 0 towards world +y and column 0
towards world -x (:func:`noodlesim.rendering.crop_rgbd`). Mirroring the pile about the bin's axes is a
symmetry of the scene (the bin and the six-finger gripper are symmetric about both), so:

- ``flips``: a left-right flip of the crop goes with x -> -x, an up-down flip with y -> -y; the
  width and depth stay. 4 variants, exact for every estimator.
- ``dihedral``: the flips and the 90-degree turns (8 variants). A turn maps the 150 x 120 mm bin onto
  another one, so it has no matching (x, y): it is refused for estimators that read x and y
  (``use_xy``), and only approximate otherwise (the six fingers are 60-degree symmetric, not 90).

Tensors as :class:`learn.data.NoodleDataset` gives them: rgb (B, 3, H, W), depth (B, 1, H, W), actions
(B, 4) = (width_mm, depth_m, x_m, y_m).
"""

from __future__ import annotations

import torch

from learn.config import Augment


def augment_batch(
    rgb: torch.Tensor,
    depth: torch.Tensor,
    actions: torch.Tensor,
    mode: Augment,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One random variant per sample, drawn from ``generator`` (None: torch's global generator, which a
    training checkpoint saves, so a resumed run draws what an uninterrupted one would); ``mode='none'``
    returns the inputs."""
    if mode == "none" or len(rgb) == 0:
        return rgb, depth, actions
    n = len(rgb)
    flip_lr = torch.rand(n, generator=generator) < 0.5
    flip_ud = torch.rand(n, generator=generator) < 0.5
    turns = torch.randint(0, 4, (n,), generator=generator) if mode == "dihedral" else torch.zeros(n, dtype=torch.long)
    rgb, depth, actions = rgb.clone(), depth.clone(), actions.clone()
    for mask, dims, col in ((flip_lr, (3,), 2), (flip_ud, (2,), 3)):
        if mask.any():
            rgb[mask] = rgb[mask].flip(dims)
            depth[mask] = depth[mask].flip(dims)
            actions[mask, col] = -actions[mask, col]
    for k in (1, 2, 3):
        mask = turns == k
        if mask.any():
            rgb[mask] = torch.rot90(rgb[mask], k, (2, 3))
            depth[mask] = torch.rot90(depth[mask], k, (2, 3))
    return rgb, depth, actions


def variant(
    rgb: torch.Tensor, depth: torch.Tensor, actions: torch.Tensor, flip_lr: bool, flip_ud: bool, turns: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One named variant of a batch (tests, test-time augmentation)."""
    if flip_lr:
        rgb, depth, actions = rgb.flip((3,)), depth.flip((3,)), actions * torch.tensor([1.0, 1.0, -1.0, 1.0])
    if flip_ud:
        rgb, depth, actions = rgb.flip((2,)), depth.flip((2,)), actions * torch.tensor([1.0, 1.0, 1.0, -1.0])
    if turns:
        rgb, depth = torch.rot90(rgb, turns, (2, 3)), torch.rot90(depth, turns, (2, 3))
    return rgb, depth, actions
