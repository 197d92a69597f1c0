"""Object instance segmentation of a heightmap, behind one interface.

- `OracleSegmenter`: instance masks from the rendered label image (projected into the
  heightmap), the simulation's stand-in for UOIS-Net-3D. It reads the label image only,
  never the simulator's state.
- `DepthSegmenter`: from the images alone, so the system can run on a real camera: cells
  higher than the table by `min_height` are foreground; depth and colour edges cut it into
  pieces; touching objects that still form one piece are split by a watershed on the
  distance to the background; tiny pieces are dropped.

Both return `Segment`s sorted by size, each with a mask and the descriptors that goal
matching and scene graphs use.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tamp_rearr.perception.heightmap import Heightmap

MIN_HEIGHT = 0.006  # m above the table: anything lower is table (tape, shadows)
NARROWEST_DIRECTIONS = 120  # 1.5 degrees apart: within 0.5 cm of a 17.5 cm box's width
MIN_AREA_CELLS = 80  # 80 cells of 2 mm = 3.2 cm^2; smaller pieces are noise or slivers


@dataclass(frozen=True)
class Segment:
    index: int
    mask: np.ndarray = field(repr=False)  # (H, W) bool
    area: int  # cells
    centroid: tuple[float, float]  # (row, col), cells
    world_xy: tuple[float, float]
    max_height: float
    mean_height: float
    axes: tuple[float, float]  # major, minor extent (m), from the mask's second moments
    angle: float  # rad, direction of the major axis in the world (x, y) plane
    color_hist: np.ndarray = field(repr=False)  # normalised hue-saturation histogram
    mean_color: tuple[float, float, float] = (0.0, 0.0, 0.0)
    label: int | None = None  # oracle only: the render label it came from
    # m: the smallest width of the part the camera saw, over 120 directions (`narrowest_seen_width`);
    # None where it was not measured (a segment built by hand).
    narrowest: float | None = None


def outline_centre(seg: Segment, grid) -> np.ndarray:
    """The middle of the segment's extent along its major and minor axes (world x, y): unlike
    the centroid, it stays put when a symmetric outline is turned end for end, and it lies
    where the object's frame usually does (a screwdriver's handle weighs its centroid 3 cm
    towards it)."""
    xs, ys = grid.to_world(*np.nonzero(seg.mask))
    major = np.array([np.cos(seg.angle), np.sin(seg.angle)])
    minor = np.array([-major[1], major[0]])
    pts = np.stack([xs, ys], axis=1)
    along, across = pts @ major, pts @ minor
    return 0.5 * (along.min() + along.max()) * major + 0.5 * (across.min() + across.max()) * minor


def seen_cells(hm: Heightmap, mask: np.ndarray):
    """World (x, y) of the mask's cells that the camera saw. Spans come from these: the
    heightmap fills an object's occlusion shadow from its top, which widens the mask away
    from the camera by up to a centimetre or two."""
    rows, cols = np.nonzero(mask)
    if hm.observed is not None and len(rows):
        from scipy.ndimage import binary_closing

        # On the mask's bounding box (and a margin the closing needs), not the whole grid.
        r0, c0 = max(rows.min() - 2, 0), max(cols.min() - 2, 0)
        box = np.s_[r0:rows.max() + 3, c0:cols.max() + 3]
        closed = binary_closing(mask[box] & hm.observed[box], iterations=1)  # gaps between pixels
        if closed.sum() >= 0.5 * len(rows):
            rows, cols = np.nonzero(closed)
            rows, cols = rows + r0, cols + c0
    return hm.grid.to_world(rows, cols)


def narrowest_seen_width(hm: Heightmap, mask: np.ndarray, directions: int = 12) -> float:
    """The seen part's smallest width over `directions` directions (m). Twelve (15 degrees
    apart) read a long box's width 1.5 cm wide when it is turned 5 degrees off them."""
    xs, ys = seen_cells(hm, mask)
    pts = np.stack([xs, ys], axis=1)
    angles = np.arange(directions) * np.pi / directions
    spans = np.ptp(pts @ np.stack([np.cos(angles), np.sin(angles)]), axis=0)
    return float(spans.min()) + hm.grid.resolution


def describe(index: int, mask: np.ndarray, hm: Heightmap, label: int | None = None) -> Segment:
    import cv2

    rows, cols = np.nonzero(mask)
    r0, c0 = rows.mean(), cols.mean()
    x, y = hm.grid.to_world(r0, c0)
    cov = np.cov(np.stack([cols, rows]).astype(float)) if len(rows) > 2 else np.eye(2)
    evals, evecs = np.linalg.eigh(cov)
    major = evecs[:, 1]
    res = hm.grid.resolution
    axes = (float(4 * np.sqrt(max(evals[1], 0)) * res), float(4 * np.sqrt(max(evals[0], 0)) * res))
    hsv = cv2.cvtColor(hm.color[rows, cols][None], cv2.COLOR_RGB2HSV)[0]
    hist, _, _ = np.histogram2d(hsv[:, 0], hsv[:, 1], bins=(12, 4), range=((0, 180), (0, 256)))
    hist = (hist / max(hist.sum(), 1)).astype(np.float32)
    heights = hm.height[mask]
    return Segment(index=index, mask=mask, area=int(mask.sum()), centroid=(float(r0), float(c0)),
                   world_xy=(float(x), float(y)), max_height=float(heights.max()),
                   mean_height=float(heights.mean()), axes=axes,
                   angle=float(np.arctan2(major[1], major[0])), color_hist=hist,
                   mean_color=tuple(float(v) for v in hm.color[mask].mean(axis=0)), label=label,
                   narrowest=narrowest_seen_width(hm, mask, NARROWEST_DIRECTIONS))


class OracleSegmenter:
    name = "oracle"

    def segment(self, hm: Heightmap) -> list[Segment]:
        foreground = hm.height > MIN_HEIGHT * 0.5
        labels = np.unique(hm.label[foreground])
        masks = []
        for lab in labels:
            if lab <= 0 or lab >= 32000:  # the world body (table, bin) and "no label" values
                continue
            mask = (hm.label == lab) & foreground
            if mask.sum() >= MIN_AREA_CELLS // 4:
                masks.append((mask, int(lab)))
        masks.sort(key=lambda m: -m[0].sum())
        return [describe(i, m, hm, lab) for i, (m, lab) in enumerate(masks)]


class DepthSegmenter:
    name = "depth"

    def __init__(self, min_height: float = MIN_HEIGHT, depth_edge: float = 0.012, color_edge: int = 60):
        self.min_height = min_height
        self.depth_edge = depth_edge  # m of height change between neighbouring cells
        self.color_edge = color_edge  # Canny high threshold on the colour image

    def segment(self, hm: Heightmap) -> list[Segment]:
        import cv2
        from scipy import ndimage

        fg = hm.height > self.min_height
        fg = ndimage.binary_opening(fg, iterations=1)
        h = hm.height.astype(np.float32)
        gy, gx = np.gradient(h)
        depth_edges = np.hypot(gx, gy) > self.depth_edge
        gray = cv2.cvtColor(hm.color, cv2.COLOR_RGB2GRAY)
        color_edges = cv2.Canny(cv2.GaussianBlur(gray, (3, 3), 0), self.color_edge // 2, self.color_edge) > 0
        # Colour edges inside one object (a label band) are common: only trust those that
        # coincide with some height change.
        step = np.hypot(gx, gy) > self.depth_edge * 0.3
        cuts = ndimage.binary_dilation(depth_edges | (color_edges & step))
        pieces, n = ndimage.label(fg & ~cuts)
        masks = []
        for i in range(1, n + 1):
            core = pieces == i
            if core.sum() < MIN_AREA_CELLS // 2:
                continue
            masks.extend(self._split(core))
        # Give the cut cells back to the nearest piece, so masks cover whole objects.
        if masks:
            stack = np.zeros(fg.shape, np.int32)
            for k, m in enumerate(masks, start=1):
                stack[m] = k
            _, (ri, ci) = ndimage.distance_transform_edt(stack == 0, return_indices=True)
            grown = np.where(fg, stack[ri, ci], 0)
            masks = self._merge_continuous([grown == k for k in range(1, len(masks) + 1)], h)
        masks = [m for m in masks if m.sum() >= MIN_AREA_CELLS]
        masks.sort(key=lambda m: -m.sum())
        return [describe(i, m, hm) for i, m in enumerate(masks)]

    @staticmethod
    def _merge_continuous(masks: list[np.ndarray], height: np.ndarray) -> list[np.ndarray]:
        """Join neighbouring pieces whose shared boundary shows no groove or step in height:
        a colour band or a curved top was cut, not a gap between two objects."""
        from scipy import ndimage

        parent = list(range(len(masks)))

        def find(i):
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        grown = [ndimage.binary_dilation(m, iterations=2) for m in masks]
        for a in range(len(masks)):
            for b in range(a + 1, len(masks)):
                border = grown[a] & grown[b]
                if border.sum() < 12:
                    continue
                side_a = height[border & masks[a]]
                side_b = height[border & masks[b]]
                if len(side_a) < 4 or len(side_b) < 4:
                    continue
                ha, hb = np.median(side_a), np.median(side_b)
                low = np.percentile(height[border], 20)
                if abs(ha - hb) < 0.012 and low > 0.75 * min(ha, hb):
                    parent[find(a)] = find(b)
        groups: dict = {}
        for i, m in enumerate(masks):
            groups.setdefault(find(i), []).append(m)
        return [np.logical_or.reduce(g) for g in groups.values()]

    @staticmethod
    def _split(mask: np.ndarray) -> list[np.ndarray]:
        """Split a piece holding several touching objects at its narrow necks (watershed on
        the distance transform, one seed per well-separated distance maximum)."""
        import cv2
        from scipy import ndimage

        dist = ndimage.distance_transform_edt(mask)
        peak = dist.max()
        if peak < 4:
            return [mask]
        seeds = (dist >= 0.6 * peak) & (dist == ndimage.maximum_filter(dist, size=9))
        seeds = ndimage.binary_dilation(seeds, iterations=2) & mask
        markers, n = ndimage.label(seeds)
        if n <= 1:
            return [mask]
        img = np.dstack([(255 * dist / peak).astype(np.uint8)] * 3)
        markers = markers.astype(np.int32)
        markers[~mask] = -1
        cv2.watershed(img, markers)
        parts = [(markers == k) & mask for k in range(1, n + 1)]
        return [p for p in parts if p.sum() > 0]


def make_segmenter(name: str):
    if name == "oracle":
        return OracleSegmenter()
    if name == "depth":
        return DepthSegmenter()
    raise ValueError(f"unknown segmenter {name!r}; expected 'oracle' or 'depth'")


def match_instances(pred: list[Segment], truth: list[Segment], iou_threshold: float = 0.5):
    """Hungarian matching of predicted to true masks by IoU: (mean IoU of matched pairs,
    fraction of true objects found with IoU >= threshold, matched pairs)."""
    from scipy.optimize import linear_sum_assignment

    if not truth:
        return 1.0, 1.0, []
    if not pred:
        return 0.0, 0.0, []
    iou = np.zeros((len(pred), len(truth)))
    for i, p in enumerate(pred):
        for j, t in enumerate(truth):
            inter = np.logical_and(p.mask, t.mask).sum()
            if inter:
                iou[i, j] = inter / np.logical_or(p.mask, t.mask).sum()
    rows, cols = linear_sum_assignment(-iou)
    pairs = [(r, c, iou[r, c]) for r, c in zip(rows, cols) if iou[r, c] > 0]
    found = sum(1 for _, _, v in pairs if v >= iou_threshold)
    mean_iou = float(np.mean([v for _, _, v in pairs])) if pairs else 0.0
    return mean_iou, found / len(truth), pairs
