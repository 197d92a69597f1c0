"""Where to put a grasped object, from the goal image alone (paper section 3.2).

A template is cut from the pre-grasp heightmap around the grasp cell; one feature extractor
(`PlacerNet`) encodes it and the goal heightmap alike, and the template's feature map over the
grasped object's mask is rotated to 16 orientations (evenly over [0, 2 pi)). The similarity of
a rotation and goal cell comes from the mean squared difference of the template's features
and the goal's around that cell: "the grasp point of this object lands here when the object
turns by this much". So the PLACE that reproduces the goal puts the TCP on the best cell with
the jaw turned by the best rotation, as Transporter Networks place (the in-hand offset is
carried along for free).

Sizes: inputs on the 4 mm grid (`nets.NET_RESOLUTION`); the template is `CROP` = 48 cells
(19.2 cm) square, cut from a `CROP_STORE` = 72-cell crop so that every rotation is filled;
features (16 learned channels and the 4 raw ones) at 8 mm, so the score maps are 75 x 56 cells
of 8 mm.

The crop has a fifth channel, the mask of the object being grasped (from the segmentation the
agent used to choose it): the template's features count over that mask only, so that in
clutter the match is of that object and not of the others under the crop.

Occupancy (the paper's depth term): the rotated object mask correlated with the current
occupancy (every other object on the table now) gives the fraction of the object's footprint
that would land on something; it is subtracted from the similarity, and `PlaceDecision` says
when the best match itself is occupied (a swap: the agent buffers the object). The footprint
is the object's whole mask (`footprint`, `FOOTPRINT_STORE` cells about the grasp cell), not
the template's 19.2 cm: an object held far off its middle (a bowl by its rim) reaches past
it, and what stood on its far side went unseen. If no cell
and rotation reaches `threshold` (calibrated on validation data, stored in the model card
and the weights file), the decision is BIN.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from tamp_rearr.policy.nets import Encoder, parameter_count

NUM_ROTATIONS = 16
CROP = 48  # cells of 4 mm: the template's side
CROP_STORE = 72  # cells: the stored crop, > CROP * sqrt(2) so rotations have no empty corners
FEATURES = 16
FEATURE_STRIDE = 2  # 4 mm input cells per feature cell
OCCUPANCY_WEIGHT = 1.0  # similarity lost per unit of footprint fraction landing on objects
OCCUPIED_FRACTION = 0.15  # the best match counts as occupied above this footprint fraction
DEFAULT_THRESHOLD = 0.5
# Cells of 4 mm (44.8 cm) of the held object's mask kept about the grasp cell for the occupancy
# check: the longest objects held at one end reach some 20 cm from the grasp point. A bowl held
# by its rim reaches 16 cm, past the template's 9.6 cm; cut there, its footprint missed an
# orange on the far side of its goal spot, which the placer called free, and the motion planner
# refused each of its 40 placements there (Table 3, 20 objects, no sequencing, episode 4 at
# 835c076).
FOOTPRINT_STORE = 112


def rotation_angles(n: int = NUM_ROTATIONS) -> np.ndarray:
    return np.arange(n) * (2 * np.pi / n)


def rotate_crops(crops: torch.Tensor, angles: torch.Tensor, out_size: int = CROP) -> torch.Tensor:
    """Rotate square crops (B, C, S, S) about their centre by world angles (B,) (counter-
    clockwise in the x-y plane, where columns are x and rows y) and keep the central
    `out_size` cells."""
    b, _, s, _ = crops.shape
    k = out_size / s
    cos, sin = torch.cos(angles), torch.sin(angles)
    # Output cell u samples the input at R(-a) u: content turns by +a.
    theta = torch.zeros(b, 2, 3, dtype=crops.dtype)
    theta[:, 0, 0], theta[:, 0, 1] = k * cos, k * sin
    theta[:, 1, 0], theta[:, 1, 1] = -k * sin, k * cos
    grid = F.affine_grid(theta, (b, crops.shape[1], out_size, out_size), align_corners=False)
    return F.grid_sample(crops, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


class PlacerNet(nn.Module):
    """One feature extractor for the template and the goal, and a learned match metric.

    Each 8 mm cell gets a feature vector: `features` learned channels (the encoder, shared by
    the crop and the goal, so that an object looks the same to both wherever it lies) beside
    the raw RGB-D channels pooled to 8 mm, each scaled by a learned weight. The template is the
    crop's feature map, rotated, over the grasped object's mask. The similarity of a goal cell
    and rotation is `bias - scale * msd`, msd the mean squared difference of template and goal
    features over the mask. With the learned channels at zero this is the raw RGB-D match
    (`benchmarks/bench_placer.py`'s baseline) up to a monotone map, so training starts from
    the raw match and learns what to add to it. (A plain dot product of features, with
    separate template and goal encoders, trained to 83 % validation match success against the
    raw match's 93 %: it rewards strong features anywhere, not the same ones.)"""

    def __init__(self, widths=(16, 32), features: int = FEATURES):
        super().__init__()
        self.encoder = Encoder(4, widths, blocks=2)
        self.head = nn.Conv2d(widths[-1], features, 1)
        with torch.no_grad():  # small, not zero: at zero no gradient reaches the encoder
            self.head.weight.mul_(0.1)
            self.head.bias.zero_()
        self.raw_weight = nn.Parameter(torch.ones(4))
        self.scale = nn.Parameter(torch.tensor(5.0))
        self.bias = nn.Parameter(torch.tensor(0.0))

    def cell_features(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 4, H, W) heightmap channels -> (B, F + 4, H/2, W/2) per-cell features."""
        raw = F.avg_pool2d(x, FEATURE_STRIDE) * self.raw_weight[None, :, None, None]
        return torch.cat([self.head(self.encoder(x)), raw], dim=1)

    def templates(self, crops: torch.Tensor, rotations: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 5, CROP_STORE, CROP_STORE) crops (channels and the object's mask) -> rotated
        template features (B, R, C, CROP/2, CROP/2), zero off the mask, and the rotated masks
        (B, R, 1, CROP/2, CROP/2). The crop is encoded once and its feature map rotated (16
        times cheaper than encoding 16 rotated crops). `rotations`: (B, r) indices of the
        rotations wanted per crop (training scores a few; None: all NUM_ROTATIONS)."""
        b = crops.shape[0]
        f = torch.cat([self.cell_features(crops[:, :4]), F.avg_pool2d(crops[:, 4:5], FEATURE_STRIDE)], dim=1)
        angles = torch.tensor(rotation_angles(), dtype=crops.dtype)
        if rotations is None:
            rotations = torch.arange(NUM_ROTATIONS).repeat(b, 1)
        r = rotations.shape[1]
        rotated = rotate_crops(f.repeat_interleave(r, dim=0), angles[rotations.reshape(-1)], out_size=CROP // FEATURE_STRIDE)
        rotated = rotated.view(b, r, *rotated.shape[1:])
        mask = (rotated[:, :, -1:] > 0.5).to(crops.dtype)
        return rotated[:, :, :-1] * mask, mask

    def goal_features(self, goal: torch.Tensor) -> torch.Tensor:
        return self.cell_features(goal)

    def logits(self, g: torch.Tensor, crops: torch.Tensor, rotations: torch.Tensor | None = None) -> torch.Tensor:
        """Goal features g (B, C, H, W) (one per crop) against crops (B, 5, S, S): similarity
        logits (B, R, H, W) over rotations (those of `rotations`, see `templates`) and goal
        feature cells."""
        t, mask = self.templates(crops, rotations)
        return self.bias - self.scale * masked_msd(g, t, mask).clamp(min=0.0)

    def forward(self, crops: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Similarity logits (B, R, H/2, W/2) of each crop against its goal."""
        return self.logits(self.goal_features(goal), crops)


def cross_correlate(g: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """g (B, F, H, W), templates t (B, R, F, k, k) -> (B, R, H, W): at cell (i, j) the sum of
    g around (i, j) times t, t's centre cell k // 2 on (i, j) (what conv2d with padding k // 2
    computes), by FFT: three times faster than conv2d here, forward and backward."""
    _, _, h, w = g.shape
    k = t.shape[-1]
    size = (h + k, w + k)  # zero padding enough that the circular correlation does not wrap
    spectrum = (torch.fft.rfft2(g, s=size)[:, None] * torch.fft.rfft2(t, s=size).conj()).sum(2)
    c = torch.roll(torch.fft.irfft2(spectrum, s=size), shifts=(k // 2, k // 2), dims=(-2, -1))
    return c[..., :h, :w]


def masked_msd(g: torch.Tensor, t: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared difference of templates t (B, R, C, k, k), zero off their masks (B, R, 1,
    k, k), and goal features g (B, C, H, W) around every cell, over the mask: (B, R, H, W).
    |t - g|^2 = |t|^2 - 2 t.g + |g|^2, each by correlation (may dip below 0 by rounding)."""
    area = mask.sum(dim=(2, 3, 4)).clamp(min=1.0)[..., None, None]
    tt = (t * t).sum(dim=(2, 3, 4))[..., None, None]
    gg = cross_correlate((g * g).sum(1, keepdim=True), mask)
    return (tt - 2.0 * cross_correlate(g, t) + gg) / area


def correlate_masks(masks: torch.Tensor, occupancy: torch.Tensor) -> torch.Tensor:
    """Fraction of each rotated footprint mask (R, k, k) landing on `occupancy` (h, w) at every
    cell, with the same alignment as PlacerNet.forward: (R, h, w)."""
    k = masks.shape[-1]
    area = masks.sum(dim=(1, 2)).clamp(min=1.0)
    corr = F.conv2d(occupancy[None, None], masks[:, None], padding=k // 2)[0, :, :occupancy.shape[0], :occupancy.shape[1]]
    return corr / area[:, None, None]


@dataclass
class PlaceDecision:
    """What the placer decided for a held object, with its maps (for the notebook).

    kind: "PLACE" (the goal spot is free), "BUFFER" (matched, but the goal spot is occupied
    now: a swap), or "BIN" (no match above the threshold: not in the goal).
    x, y: where the TCP goes down (the grasp point's place); rotation: how far the object
    turns (rad), so the jaw's yaw at release is the grasp yaw plus this."""

    kind: str
    x: float
    y: float
    rotation: float
    similarity: float  # best similarity (probability) over the maps
    occupied_fraction: float  # of the footprint, at the best match
    score_map: np.ndarray = field(repr=False)  # (R, h, w) similarity minus occupancy
    similarity_map: np.ndarray = field(repr=False)  # (R, h, w) probabilities
    cell: tuple[int, int, int] = (0, 0, 0)  # (rotation, row, col) on the feature grid
    # Set where the agent's check against the matched goal object changed the place: how far
    # (m) the placer's place would have left the object's centre off the goal's, and the goal
    # overlap (IoU) at the placer's turn and at the registration's that replaced it.
    centre_correction: float | None = None
    turn_from_registration: tuple | None = None
    # Set where the agent placed it although the placer found the spot occupied, the occupant
    # being a goal object at its own goal beside it.
    beside_home_object: bool = False
    # Set where the agent counted a free-looking spot as occupied: the object's last placement
    # there lay partly on something and did not hold (agent.PLACED_OVER_FRACTION).
    placed_over_before: bool = False
    # Set where the agent counted a spot partly on something as occupied because the object was
    # set aside from it before, its placements there refused for a neighbour.
    crowded_before: bool = False

    def summary(self) -> dict:
        out = {"kind": self.kind, "x": self.x, "y": self.y, "rotation": self.rotation,
               "similarity": self.similarity, "occupied_fraction": self.occupied_fraction,
               "cell": list(self.cell)}
        if self.centre_correction is not None:
            out["centre_correction_m"] = self.centre_correction
        if self.turn_from_registration is not None:
            out["turn_from_registration_iou"] = list(self.turn_from_registration)
        if self.beside_home_object:
            out["beside_home_object"] = True
        if self.placed_over_before:
            out["placed_over_before"] = True
        if self.crowded_before:
            out["crowded_before"] = True
        return out


def feature_grid(grid):
    """The grid of the placer's score maps (8 mm cells, same origin as the heightmaps)."""
    from tamp_rearr.perception.heightmap import HeightmapGrid

    return HeightmapGrid(grid.x_range, grid.y_range, grid.resolution * FEATURE_STRIDE)


def crop_around(array: np.ndarray, row: int, col: int, size: int = CROP_STORE) -> np.ndarray:
    """A (C, size, size) crop of a (C, H, W) array centred on (row, col), zero outside."""
    c, h, w = array.shape
    out = np.zeros((c, size, size), array.dtype)
    r0, c0 = row - size // 2, col - size // 2
    rs, re = max(r0, 0), min(r0 + size, h)
    cs, ce = max(c0, 0), min(c0 + size, w)
    if rs < re and cs < ce:
        out[:, rs - r0:re - r0, cs - c0:ce - c0] = array[:, rs:re, cs:ce]
    return out


class Placer:
    """The runtime placer: a trained PlacerNet and its calibrated BIN threshold."""

    def __init__(self, net: PlacerNet, threshold: float = DEFAULT_THRESHOLD):
        self.net = net.eval()
        self.threshold = float(threshold)

    def decide(self, crop: np.ndarray, goal: np.ndarray, occupancy: np.ndarray, net_grid,
               goal_region: np.ndarray | None = None, footprint: np.ndarray | None = None) -> PlaceDecision:
        """crop: (5, CROP_STORE, CROP_STORE) template input around the grasp cell (channels of
        `nets.heightmap_channels` plus the object's mask); goal: (4, H, W) goal input;
        occupancy: (H, W) bool, cells occupied now by anything but the held object;
        net_grid: the 4 mm grid of these arrays. goal_region: (H, W) bool, where in the goal
        the object is known to be (its matched goal segment): the search stays inside it and
        the BIN threshold does not apply (the match already said "in the goal").
        footprint: (S, S) the object's mask about the grasp cell (at S // 2; `crop_around`,
        FOOTPRINT_STORE cells), for the occupancy; without it, the crop's mask channel."""
        with torch.no_grad():
            logits = self.net(torch.from_numpy(crop[None]).float(), torch.from_numpy(goal[None]).float())[0]
            prob = torch.sigmoid(logits)
            held = crop[4] if footprint is None else footprint
            mask = torch.from_numpy(np.ascontiguousarray(held, dtype=np.float32))[None, None]
            masks = rotate_crops(mask.repeat(NUM_ROTATIONS, 1, 1, 1),
                                 torch.tensor(rotation_angles(), dtype=torch.float32), out_size=footprint_side(held))[:, 0]
            masks = F.avg_pool2d(masks[:, None], FEATURE_STRIDE)[:, 0]
            overlap = correlate_masks(masks, _on_feature_grid(occupancy, prob.shape[1:], F.avg_pool2d))
        region = None
        if goal_region is not None:
            region = _on_feature_grid(goal_region, prob.shape[1:], F.max_pool2d) > 0
            prob = torch.where(region[None], prob, torch.zeros_like(prob))
        score = prob - OCCUPANCY_WEIGHT * overlap
        best_sim = float(prob.max())
        r, i, j = np.unravel_index(int(torch.argmax(prob)), prob.shape)
        fgrid = feature_grid(net_grid)
        x, y = fgrid.to_world(i, j)
        occupied = float(overlap[r, i, j])
        if goal_region is None and best_sim < self.threshold:
            kind = "BIN"
        elif occupied > OCCUPIED_FRACTION:
            kind = "BUFFER"
        else:
            kind = "PLACE"
            # Among free placements, the best score (the paper's similarity minus depth term).
            masked = score if region is None else torch.where(region[None], score, torch.full_like(score, -2.0))
            r, i, j = np.unravel_index(int(torch.argmax(masked)), score.shape)
            x, y = fgrid.to_world(i, j)
            occupied = float(overlap[r, i, j])
        return PlaceDecision(kind=kind, x=float(x), y=float(y), rotation=float(rotation_angles()[r]),
                             similarity=best_sim, occupied_fraction=occupied, score_map=score.numpy(),
                             similarity_map=prob.numpy(), cell=(int(r), int(i), int(j)))


def footprint_side(mask: np.ndarray) -> int:
    """The side (cells) of the square about `mask`'s centre cell (S // 2 of its S) that holds
    the mask turned any way: a multiple of 4 (so that its 8 mm pooling keeps the grasp cell at
    the centre that `correlate_masks` aligns), CROP at least (the footprint of an object held
    near its middle is the template's, as before), S at most."""
    rows, cols = np.nonzero(mask > 0)
    top = mask.shape[0] // 4 * 4
    if not len(rows):
        return min(CROP, top)
    c = mask.shape[0] // 2
    reach = float(np.hypot(rows - c, cols - c).max()) + 1.0
    return int(min(max(int(np.ceil(2.0 * reach / 4.0)) * 4, CROP), top))


def _on_feature_grid(cells: np.ndarray, shape, pool) -> torch.Tensor:
    """A (H, W) map of 4 mm cells pooled to the score maps' 8 mm cells, cut or zero-padded to
    `shape` (an odd number of cells leaves the last one out)."""
    m = pool(torch.from_numpy(cells.astype(np.float32))[None, None], FEATURE_STRIDE)[0, 0]
    m = F.pad(m, (0, max(0, shape[1] - m.shape[1]), 0, max(0, shape[0] - m.shape[0])))
    return m[:shape[0], :shape[1]]


def load_placer(path) -> Placer:
    """Load trained weights; a missing or corrupt file says which file and how to make it."""
    from tamp_rearr.assets.weights import load_weights

    def build(state):
        net = PlacerNet()
        net.load_state_dict(state["model"])
        return Placer(net, float(state["threshold"]))

    return load_weights(path, "placer", "tamp-rearr train placer", build)


def describe_architecture() -> str:
    n = parameter_count(PlacerNet())
    return (f"one encoder for template and goal (ResNet-style, widths 16-32, two residual blocks per stage, "
            f"stride 2), a 1x1 head to {FEATURES} learned features beside the 4 raw RGB-D channels (learned "
            f"weights) per 8 mm cell; template {CROP} cells of 4 mm over the grasped object's mask, "
            f"{NUM_ROTATIONS} rotations over 2 pi; similarity bias - scale * mean squared feature difference "
            f"over the mask; {n} parameters")
