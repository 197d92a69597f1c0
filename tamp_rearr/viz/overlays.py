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
    if title:
        cv2.rectangle(img, (0, 0), (img.shape[1], 22), (0, 0, 0), -1)
        cv2.putText(img, title, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, WHITE, 1, cv2.LINE_AA)
    return img


def save_rgb(path, img: np.ndarray) -> None:
    import cv2

    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
