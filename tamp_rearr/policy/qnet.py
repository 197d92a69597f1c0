"""Push and grasp Q-maps over 16 rotations (paper section 3.1, after VPG).

Input: the 4 mm heightmap (150 x 112 cells over the workspace; `nets.heightmap_channels`:
colour normalised by fixed means, height x 10), zero-padded to a 192-cell square so that
every rotation keeps the whole workspace. The padded map is rotated to each orientation, a
fully convolutional ResNet-style trunk (`nets.Encoder`, stride 4; compact by default, a wider
one selectable) encodes it, two heads of three 1x1 convolutions with batch norm and ReLU
before each give one Q value per cell, bilinear upsampling restores 4 mm cells, and the map
is rotated back and cropped: Q[rotation, row, col] on the heightmap grid.

Rotations follow the project's convention: GRASP over [0, pi) (a parallel-jaw grasp at
theta equals one at theta + pi), 16 steps of 11.25 degrees; PUSH over [0, 2 pi), 16 steps of
22.5 degrees. The trunk runs once per distinct angle of the union (24 angles).

A GRASP at rotation a means the jaw yaw theta = a (the Action's theta: the jaw closes along
the TCP's y axis, at a - pi/2); a PUSH at rotation a pushes in the world direction a.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from tamp_rearr.policy.nets import Encoder, parameter_count

NUM_ROTATIONS = 16
PAD = 192  # cells: the padded square side (>= the 150 x 112 map's diagonal, a multiple of 8)
TRUNKS = {"compact": (16, 32, 48), "wide": (32, 64, 96)}
GRASP_DEPTH = 0.03  # m below the local top where the pads close
MIN_GRASP_Z = 0.012


def grasp_angles() -> np.ndarray:
    return np.arange(NUM_ROTATIONS) * (np.pi / NUM_ROTATIONS)


def push_angles() -> np.ndarray:
    return np.arange(NUM_ROTATIONS) * (2 * np.pi / NUM_ROTATIONS)


def _union_angles():
    """Distinct angles (rad) and, per primitive, the index of each of its rotations in them."""
    keys = {}
    for a in np.r_[grasp_angles(), push_angles()]:
        keys.setdefault(round(float(a), 9), len(keys))
    angles = np.array(list(keys.keys()))
    return (angles, np.array([keys[round(float(a), 9)] for a in grasp_angles()]),
            np.array([keys[round(float(a), 9)] for a in push_angles()]))


def rotate(x: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
    """Rotate square maps (B, C, S, S) about their centre by world angles (B,): content turns
    counter-clockwise in the x-y plane (columns x, rows y)."""
    cos, sin = torch.cos(angles), torch.sin(angles)
    theta = torch.zeros(len(angles), 2, 3, dtype=x.dtype)
    theta[:, 0, 0], theta[:, 0, 1] = cos, sin
    theta[:, 1, 0], theta[:, 1, 1] = -sin, cos
    grid = F.affine_grid(theta, x.shape, align_corners=False)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


def pad_to_square(x: torch.Tensor, size: int = PAD):
    """Centre a (B, C, H, W) map in a (B, C, size, size) square; returns it and the offsets."""
    h, w = x.shape[-2:]
    top, left = (size - h) // 2, (size - w) // 2
    return F.pad(x, (left, size - w - left, top, size - h - top)), (top, left)


def _head(channels: int) -> nn.Sequential:
    return nn.Sequential(nn.BatchNorm2d(channels), nn.ReLU(inplace=True), nn.Conv2d(channels, 64, 1, bias=False),
                         nn.BatchNorm2d(64), nn.ReLU(inplace=True), nn.Conv2d(64, 32, 1, bias=False),
                         nn.BatchNorm2d(32), nn.ReLU(inplace=True), nn.Conv2d(32, 1, 1))


class QNet(nn.Module):
    def __init__(self, trunk: str = "compact"):
        super().__init__()
        if trunk not in TRUNKS:
            raise ValueError(f"unknown trunk {trunk!r}; expected one of {sorted(TRUNKS)}")
        self.trunk_name = trunk
        self.trunk = Encoder(4, TRUNKS[trunk], blocks=1)
        self.push_head = _head(self.trunk.out_channels)
        self.grasp_head = _head(self.trunk.out_channels)
        self.angles, self.grasp_index, self.push_index = _union_angles()

    def forward(self, heightmap: torch.Tensor, which=None):
        """heightmap (B, 4, H, W) -> push Q (B, 16, H, W), grasp Q (B, 16, H, W).
        `which`: optional list of (primitive, rotation) to compute only those maps (training)."""
        b, _, h, w = heightmap.shape
        padded, (top, left) = pad_to_square(heightmap)
        if which is None:
            wanted = list(range(len(self.angles)))
        else:
            wanted = sorted({int((self.grasp_index if p == "GRASP" else self.push_index)[r]) for p, r in which})
        maps_push, maps_grasp = {}, {}
        for k in wanted:
            a = torch.full((b,), float(self.angles[k]), dtype=heightmap.dtype)
            # Rotating the input by -a makes the rotation-a action axis-aligned for the trunk.
            f = self.trunk(rotate(padded, -a))
            up = lambda q: F.interpolate(q, scale_factor=self.trunk.stride, mode="bilinear",  # noqa: E731
                                         align_corners=False)
            back = lambda q: rotate(up(q), a)[..., top:top + h, left:left + w]  # noqa: E731
            maps_push[k] = back(self.push_head(f))[:, 0]
            maps_grasp[k] = back(self.grasp_head(f))[:, 0]
        nan = torch.full((b, h, w), float("nan"), dtype=heightmap.dtype)
        push = torch.stack([maps_push.get(int(k), nan) for k in self.push_index], dim=1)
        grasp = torch.stack([maps_grasp.get(int(k), nan) for k in self.grasp_index], dim=1)
        return push, grasp


@dataclass
class QChoice:
    """The action the Q-maps chose, in heightmap cells and in the world."""

    kind: str  # "GRASP" or "PUSH"
    rotation: int
    row: int
    col: int
    q: float
    x: float
    y: float
    z: float
    theta: float
    best_push: float
    best_grasp: float
    push_map: np.ndarray = field(repr=False, default=None)
    grasp_map: np.ndarray = field(repr=False, default=None)

    def summary(self) -> dict:
        return {"kind": self.kind, "rotation": self.rotation, "cell": [self.row, self.col], "q": self.q,
                "best_push": self.best_push, "best_grasp": self.best_grasp}


# m: a heightmap cell higher than this is on an object (a grasp candidate); push starts are
# free cells within PUSH_REACH of one (a push from farther away moves nothing).
OBJECT_HEIGHT = 0.01
PUSH_REACH = 0.06


def action_masks(height: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """Cells where each primitive may act, from the heightmap alone: (push, grasp). A fixed
    prior, not learned: a grasp of bare table or a push that starts on top of an object or
    in empty space is never worth a trial."""
    from scipy.ndimage import binary_dilation

    occupied = height > OBJECT_HEIGHT
    near = binary_dilation(occupied, iterations=max(1, int(round(PUSH_REACH / resolution))))
    free = ~binary_dilation(occupied, iterations=2)
    return near & free, occupied


def pushes_kept_inside(shape: tuple[int, int], resolution: float, length: float, margin: float) -> np.ndarray:
    """(16, H, W) bool: the push of each rotation from each cell ends at least `margin` inside
    the heightmap (the workspace), so the object it moves stays in view. A fixed prior: the
    training reward never saw the edge (an object pushed out of the workspace reads as a
    successful push: the depth image changed)."""
    h, w = shape
    rows, cols = np.indices(shape)
    out = np.zeros((NUM_ROTATIONS, h, w), bool)
    m = margin / resolution
    for r, a in enumerate(push_angles()):
        end_c = cols + np.cos(a) * length / resolution  # columns are x
        end_r = rows + np.sin(a) * length / resolution  # rows are y
        out[r] = (end_c >= m) & (end_c <= w - 1 - m) & (end_r >= m) & (end_r <= h - 1 - m)
    return out


def grasps_with_fingers_on_map(shape: tuple[int, int], resolution: float, reach: float) -> np.ndarray:
    """(16, H, W) bool: both open fingers of the grasp of each rotation at each cell come down
    on the heightmap (their middles, `reach` either side of the TCP along the jaw, lie inside
    it). A fixed prior, like `pushes_kept_inside`: what a finger beyond the edge meets is not
    seen, and the fingers landed on it or closed on nothing in 15 of the 20 executed grasps
    with one finger off the map (full-arm benchmark, 10 objects, 97d439e; 7 of 28 otherwise)."""
    h, w = shape
    rows, cols = np.indices(shape)
    out = np.ones((NUM_ROTATIONS, h, w), bool)
    for r, a in enumerate(grasp_angles()):
        # The jaw closes along (sin a, -cos a) in world x, y; columns are x, rows are y.
        dc, dr = np.sin(a) * reach / resolution, -np.cos(a) * reach / resolution
        for side in (1.0, -1.0):
            c, rr = cols + side * dc, rows + side * dr
            out[r] &= (c >= 0) & (c <= w - 1) & (rr >= 0) & (rr <= h - 1)
    return out


def pushes_reaching(cells: np.ndarray, resolution: float, length: float, half_width: float = 0.02) -> np.ndarray:
    """(16, H, W) bool: the push of each rotation from each cell comes within `half_width`
    (the closed fingers, and what they shove) of one of `cells` (H, W bool) along its first
    `length` of stroke."""
    from scipy.ndimage import binary_dilation

    h, w = cells.shape
    out = np.zeros((NUM_ROTATIONS, h, w), bool)
    if not cells.any():
        return out
    grown = binary_dilation(cells, iterations=max(1, int(round(half_width / resolution))))
    for r, a in enumerate(push_angles()):
        for s in np.arange(0.0, length + resolution / 2, resolution):
            dc, dr = int(round(np.cos(a) * s / resolution)), int(round(np.sin(a) * s / resolution))
            # A start at (row, col) reaches (row + dr, col + dc) after s.
            src = grown[max(dr, 0):h + min(dr, 0), max(dc, 0):w + min(dc, 0)]
            out[r, max(-dr, 0):h + min(-dr, 0), max(-dc, 0):w + min(-dc, 0)] |= src
    return out


def rotations_carrying_into(mask: np.ndarray, cells: np.ndarray, resolution: float, length: float) -> np.ndarray:
    """(16,) bool: a push of each rotation that carried the object (`mask`, H x W bool) its
    whole `length` would sweep its footprint over one of `cells` (H x W bool) or off the map.
    The fingers' own lane is `pushes_reaching`'s; this is the object's: a mug pushed 10 cm
    along -y near the far edge carried a standing mustard bottle and a banana ahead of it out
    of the workspace (Q-map cell, 10 objects, episode 0, step 21 at 2950081)."""
    out = np.zeros(NUM_ROTATIONS, bool)
    rows, cols = np.nonzero(mask)
    if not len(rows):
        return out
    h, w = mask.shape
    for r, a in enumerate(push_angles()):
        for s in np.arange(resolution, length + resolution / 2, resolution):
            dr, dc = int(round(np.sin(a) * s / resolution)), int(round(np.cos(a) * s / resolution))
            rr, cc = rows + dr, cols + dc
            if rr.min() < 0 or cc.min() < 0 or rr.max() >= h or cc.max() >= w or cells[rr, cc].any():
                out[r] = True
                break
    return out


def grasp_height(height: np.ndarray, row: int, col: int, resolution: float) -> float:
    """TCP height for a grasp at a cell: GRASP_DEPTH below the highest point within 1 cm."""
    k = max(1, int(round(0.01 / resolution)))
    top = float(height[max(row - k, 0):row + k + 1, max(col - k, 0):col + k + 1].max())
    return max(MIN_GRASP_Z, top - GRASP_DEPTH)


def select_action(push_q: np.ndarray, grasp_q: np.ndarray, mask: np.ndarray | None, height: np.ndarray,
                  net_grid, push_mask: np.ndarray | None = None) -> QChoice:
    """The highest Q over both primitives, every rotation and cell: the GRASP maps restricted
    to `mask` (the sequenced object, on the 4 mm grid; None: anywhere), the PUSH maps to
    `push_mask` (None: anywhere). Grasp height from the heightmap (`grasp_height`)."""
    g = np.where(mask[None], grasp_q, -np.inf) if mask is not None else grasp_q
    p = np.where(push_mask[None], push_q, -np.inf) if push_mask is not None else push_q
    gi = np.unravel_index(int(np.nanargmax(g)), g.shape)
    pi = np.unravel_index(int(np.nanargmax(p)), p.shape)
    best_g, best_p = float(g[gi]), float(p[pi])
    kind, (r, row, col) = ("GRASP", gi) if best_g >= best_p else ("PUSH", pi)
    x, y = net_grid.to_world(row, col)
    if kind == "GRASP":
        z, theta = grasp_height(height, row, col, net_grid.resolution), float(grasp_angles()[r])
    else:
        z, theta = 0.0, float(push_angles()[r])
    return QChoice(kind, int(r), int(row), int(col), best_g if kind == "GRASP" else best_p, float(x), float(y), z,
                   theta, best_p if np.isfinite(best_p) else float("-inf"),
                   best_g if np.isfinite(best_g) else float("-inf"), push_q, grasp_q)


def q_maps(net: "QNet", channels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inference: (4, H, W) network input -> push Q (16, H, W), grasp Q (16, H, W)."""
    net.eval()
    with torch.no_grad():
        push, grasp = net(torch.from_numpy(np.ascontiguousarray(channels, np.float32))[None])
    return push[0].numpy(), grasp[0].numpy()


def load_qnet(path) -> "QNet":
    """The shipped Q-network (`models/qnet.pt`); a missing or corrupt file names the command."""
    from tamp_rearr.assets.weights import load_weights

    def build(state):
        net = QNet(state.get("trunk", "compact"))
        net.load_state_dict(state["model"])
        return net.eval()

    return load_weights(path, "Q-network", "tamp-rearr train qnet", build)


def describe_architecture(trunk: str = "compact") -> str:
    return (f"input 4 mm RGB-D heightmap padded to {PAD}x{PAD}; trunk {trunk} {TRUNKS[trunk]} (ResNet-style, "
            f"stride 4); heads: 3 x (BN, ReLU, 1x1 conv) for PUSH and GRASP; bilinear upsampling; 16 grasp rotations "
            f"over [0, pi), 16 push rotations over [0, 2 pi); {parameter_count(QNet(trunk))} parameters")
