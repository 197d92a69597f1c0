"""Pictures of decisions: segmentation, the scene graph drawn on the image, the chosen object.

Drawn on the heightmap's colour image (top-down, [row, col] = [y, x]), scaled up for
legibility. Targets are outlined in green, non-targets in red, the chosen object thick in
yellow; graph edges join object centres, and the robot vertex sits on the workspace edge
nearest the robot base.
"""

from __future__ import annotations

import numpy as np

GREEN, RED, YELLOW, BLUE, WHITE = (40, 200, 60), (230, 40, 40), (255, 220, 0), (40, 120, 255), (255, 255, 255)


def _robot_cell(hm):
    from tamp_rearr.graphs.scene_graph import ROBOT_XY

    h, w = hm.grid.shape
    row, col = hm.grid.to_cell(*ROBOT_XY)
    return int(np.clip(row, 0, h - 1)), int(np.clip(col, 0, w - 1))


def decision_overlay(hm, segments, graph=None, goal_of=None, chosen=None, scale: int = 3,
                     title: str | None = None) -> np.ndarray:
    """RGB image of the heightmap with segments, graph and choice drawn on it."""
    import cv2

    img = cv2.resize(hm.color, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    centre = {}
    for s in segments:
        r, c = s.centroid
        centre[s.index] = (int(c * scale), int(r * scale))
        colour = RED if goal_of is not None and goal_of.get(s.index) is None else GREEN
        contours, _ = cv2.findContours(s.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        contours = [cnt * scale for cnt in contours]
        cv2.drawContours(img, contours, -1, YELLOW if s.index == chosen else colour, 4 if s.index == chosen else 2)
    if graph is not None:
        rr, rc = _robot_cell(hm)
        centre["robot"] = (rc * scale + 6, rr * scale)
        for u, v in graph.edges():
            if u in centre and v in centre:
                cv2.line(img, centre[u], centre[v], BLUE, 2, cv2.LINE_AA)
        for n, p in centre.items():
            cv2.circle(img, p, 6 if n == "robot" else 4, BLUE if n == "robot" else WHITE, -1)
        cv2.putText(img, "robot", (centre["robot"][0] + 8, centre["robot"][1] + 5), cv2.FONT_HERSHEY_SIMPLEX,
                    0.5, BLUE, 1, cv2.LINE_AA)
    for s in segments:
        label = str(s.index) if goal_of is None or goal_of.get(s.index) is None else f"{s.index}>g{goal_of[s.index]}"
        cv2.putText(img, label, (centre[s.index][0] + 5, centre[s.index][1] - 5), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, WHITE, 1, cv2.LINE_AA)
    _title(img, title)
    return img


def save_rgb(path, img: np.ndarray) -> None:
    import cv2

    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


def heat(values: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A (h, w) map as an RGB heat image resized to `shape` (rows, cols), scaled to its range."""
    import cv2

    v = np.asarray(values, dtype=np.float32)
    lo, hi = float(np.nanmin(v)), float(np.nanmax(v))
    norm = np.zeros_like(v) if hi <= lo else (v - lo) / (hi - lo)
    img = cv2.applyColorMap((norm * 255).astype(np.uint8), cv2.COLORMAP_JET)[:, :, ::-1]
    return cv2.resize(img, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)


def _mark(img, grid, x, y, scale, colour, theta=None, label=None):
    import cv2

    row, col = grid.to_cell(x, y)
    p = (int((col + 0.5) * scale), int((row + 0.5) * scale))
    cv2.circle(img, p, 7, colour, 2, cv2.LINE_AA)
    if theta is not None:
        d = np.array([np.cos(theta), np.sin(theta)]) * 18
        cv2.arrowedLine(img, p, (int(p[0] + d[0]), int(p[1] + d[1])), colour, 2, cv2.LINE_AA, tipLength=0.3)
    if label:
        cv2.putText(img, label, (p[0] + 9, p[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)


def action_overlay(hm, action: dict, scale: int = 3, title: str | None = None) -> np.ndarray:
    """The observation with an executed GRASP (jaw yaw) or PUSH (direction) marked on it."""
    import cv2

    img = cv2.resize(hm.color, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    kind = action.get("kind")
    if kind in ("GRASP", "PUSH", "PLACE"):
        theta = action.get("theta", 0.0)
        if kind == "GRASP":  # draw the direction the jaw closes in (the TCP's y axis)
            theta = theta - np.pi / 2
        _mark(img, hm.grid, action["x"], action["y"], scale, YELLOW, theta, kind)
    _title(img, title)
    return img


def placement_overlay(goal_hm, score_map: np.ndarray, decision: dict, scale: int = 3,
                      title: str | None = None) -> np.ndarray:
    """The goal image blended with one of the placer's maps (R, h, w) at the decision's
    rotation (blue low, red high), the chosen place (or the best match, for BUFFER / BIN)
    marked."""
    import cv2

    base = cv2.resize(goal_hm.color, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    r = int(decision.get("cell", [0])[0])
    heat_img = heat(score_map[r], base.shape[:2])
    img = (0.55 * base + 0.45 * heat_img).astype(np.uint8)
    colour = {"PLACE": GREEN, "BUFFER": YELLOW, "BIN": RED}.get(decision.get("kind"), WHITE)
    _mark(img, goal_hm.grid, decision["x"], decision["y"], scale, colour, decision.get("rotation"),
          f"{decision.get('kind')} {decision.get('similarity', 0):.2f}")
    _title(img, title)
    return img


def qmap_overlay(hm, choice, kind: str, net_grid, scale: int = 3, title: str | None = None) -> np.ndarray:
    """The observation blended with the best `kind` ("PUSH" or "GRASP") Q-map of a Q-map
    decision (`qnet.QChoice`, maps on `net_grid` over the same workspace as `hm`), at the
    rotation of its best cell (blue low, red high); that cell marked with its direction:
    yellow when it is the chosen action, white otherwise."""
    import cv2

    from tamp_rearr.policy.qnet import grasp_angles, push_angles

    maps = choice.grasp_map if kind == "GRASP" else choice.push_map
    if choice.kind == kind:
        r, row, col = choice.rotation, choice.row, choice.col
    else:
        r, row, col = np.unravel_index(int(np.nanargmax(maps)), maps.shape)
    base = cv2.resize(hm.color, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    img = (0.5 * base + 0.5 * heat(maps[r], base.shape[:2])).astype(np.uint8)
    theta = float((grasp_angles() if kind == "GRASP" else push_angles())[r])
    if kind == "GRASP":
        theta -= np.pi / 2  # draw the direction the jaw closes in
    x, y = net_grid.to_world(row, col)
    _mark(img, hm.grid, float(x), float(y), scale, YELLOW if choice.kind == kind else WHITE, theta,
          f"{kind} Q {float(maps[r, row, col]):.2f}")
    _title(img, title)
    return img


def _title(img, title):
    import cv2

    if title:
        cv2.rectangle(img, (0, 0), (img.shape[1], 22), (0, 0, 0), -1)
        cv2.putText(img, title, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, WHITE, 1, cv2.LINE_AA)
