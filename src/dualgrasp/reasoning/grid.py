"""Size-adaptive grids on object crops: what the reasoner sees in step 2.

For each object, the view that sees it best gives a crop around its mask. The grid's rows
and columns come from the object's metric size as the crop shows it (its mask's extent in
pixels times its measured depth over the focal length), so that one cell is about the size
of the gripper (default 0.08 m, the
Panda's opening). Cells are numbered 1..rows*cols row-major from the top left. Each cell
maps back to the object's pixels inside it and, through that view's depth, to 3-D points:
the grasp region if the reasoner picks it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from dualgrasp.geometry.camera import PinholeCamera
from dualgrasp.geometry.proposals import ObjectProposal, SupportPlane
from dualgrasp.geometry.transforms import apply
from dualgrasp.reasoning.base import CellGeometry
from dualgrasp.scene import Observation

__all__ = ["ObjectGrid", "make_grid", "draw_grid", "mark_cells", "LEFT_COLOR", "RIGHT_COLOR"]

#: Colours (RGB) of the left and right hands in every drawing.
LEFT_COLOR = (40, 120, 255)
RIGHT_COLOR = (255, 80, 40)
MAX_CELLS_PER_AXIS = 8
MIN_CROP_SIDE = 320


@dataclass(frozen=True)
class ObjectGrid:
    """A gridded crop of one object.

    Attributes:
        name: Object name.
        proposal: Proposal id.
        view: Index of the view the crop comes from.
        box: ``(u0, v0, u1, v1)`` crop bounds in that view's pixels (exclusive max).
        rows, cols: Grid size.
        scale: Crop pixels per image pixel (crops are enlarged for legibility).
        image: (h, w, 3) the crop with the numbered grid drawn (what the reasoner sees).
        plain: (h, w, 3) the crop without annotations.
        cells: Geometry per cell, in label order.
        cell_points: Per cell label, (N, 3) base-frame points of the object's pixels in it.
        image_right_in_base: (3,) base direction of the image's +u axis.
        camera: The view's pinhole camera; ``T_base_cam``: (4, 4) its pose (to project points
            into the crop, :meth:`cells_of`).
        plane: The support plane the cells' heights are measured from (None: base z), for the
            height test of :meth:`in_cells`.
    """

    name: str
    proposal: int
    view: int
    box: tuple[int, int, int, int]
    rows: int
    cols: int
    scale: float
    image: np.ndarray
    plain: np.ndarray
    cells: tuple[CellGeometry, ...]
    cell_points: dict[str, np.ndarray]
    image_right_in_base: np.ndarray
    camera: PinholeCamera
    T_base_cam: np.ndarray
    plane: SupportPlane | None = None

    @property
    def labels(self) -> list[str]:
        return [c.label for c in self.cells]

    def cell_rect(self, label: str) -> tuple[int, int, int, int]:
        """``(x0, y0, x1, y1)`` of a cell in the crop image's pixels."""
        k = int(label) - 1
        r, c = divmod(k, self.cols)
        h, w = self.plain.shape[:2]
        return (int(round(c * w / self.cols)), int(round(r * h / self.rows)),
                int(round((c + 1) * w / self.cols)), int(round((r + 1) * h / self.rows)))

    def grid_coords(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) continuous ``(col, row)`` grid coordinates of base-frame points (N, 3) projected
        into the crop (cell ``r * cols + c + 1`` spans ``[c, c + 1) x [r, r + 1)``); NaN behind
        the camera."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        uv, _ = self.camera.project(apply(np.linalg.inv(self.T_base_cam), pts))
        u0, v0, u1, v1 = self.box
        return np.stack([(uv[:, 0] - u0) * self.cols / (u1 - u0), (uv[:, 1] - v0) * self.rows / (v1 - v0)], axis=1)

    def cells_of(self, points: np.ndarray) -> np.ndarray:
        """(N,) label of the cell each base-frame point (N, 3) falls in when projected into the
        crop (what the reasoner sees there), "" outside the crop or behind the camera."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        uv, _ = self.camera.project(apply(np.linalg.inv(self.T_base_cam), pts))
        u0, v0, u1, v1 = self.box
        with np.errstate(invalid="ignore"):
            # The pixel, then its cell by the same integer rule as the cells' own pixels.
            du, dv = np.rint(uv[:, 0]) - u0, np.rint(uv[:, 1]) - v0
            inside = (du >= 0) & (du < u1 - u0) & (dv >= 0) & (dv < v1 - v0)
            col = np.where(inside, du, 0) * self.cols // (u1 - u0)
            row = np.where(inside, dv, 0) * self.rows // (v1 - v0)
        label = np.where(inside, row * self.cols + col + 1, 0).astype(np.int64)
        return np.where(inside, label.astype(str), "")

    def in_cells(self, points: np.ndarray, labels: list[str], grow: float = 0.25) -> np.ndarray:
        """(N,) True for base-frame points (N, 3) that project into the union of cells, each cell
        grown by ``grow`` of a cell on every side (a thin object's axis runs along a cell border).

        A point in a cell's grown border, outside the cell itself, counts only if its height above
        the support plane is not under the lowest of the cell's own points: the border is there
        for more of the same part beside the cell (a lying handle's other half), not for the part
        under it. A grasp's contact centre lies inside the object, behind the surface the crop
        shows, and a camera looking down sees a point behind the surface higher in the image than
        the surface point at its height: the border below a bottle's cap cell takes in grasps
        centred on the neck under the cap, whose height says so. Over the cell's highest point the
        border stays: a grasp closing on a rim or an edge from above centres at its top, and a part
        above the cell shows in the cells above it, not in this one's border."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        cr = self.grid_coords(pts)
        out = np.zeros(len(cr), dtype=bool)
        height = (self.plane.height(pts) if self.plane is not None else pts[:, 2]) if grow > 0 else None
        with np.errstate(invalid="ignore"):
            for lab in labels:
                r, c = divmod(int(lab) - 1, self.cols)
                out |= (cr[:, 0] >= c) & (cr[:, 0] < c + 1) & (cr[:, 1] >= r) & (cr[:, 1] < r + 1)
                if grow <= 0:
                    continue
                border = ((cr[:, 0] >= c - grow) & (cr[:, 0] < c + 1 + grow)
                          & (cr[:, 1] >= r - grow) & (cr[:, 1] < r + 1 + grow))
                cell = self.cells[int(lab) - 1]
                if cell.num_points:
                    border &= height >= cell.bottom_height
                out |= border
        return out

    def region(self, labels: list[str]) -> np.ndarray:
        """(N, 3) base-frame points of the union of cells."""
        parts = [self.cell_points[str(lab)] for lab in labels if str(lab) in self.cell_points]
        return np.concatenate(parts) if parts else np.zeros((0, 3))


def _cells_for(extent_m: float, cell: float) -> int:
    # A quarter-cell of slack: a 9 cm object is one cell, not two.
    return int(np.clip(np.ceil(extent_m / cell - 0.25), 1, MAX_CELLS_PER_AXIS))


def cell_edge(width_m: float, height_m: float, cell_size: float = 0.08, min_cells: int = 5,
              min_cell: float = 0.025) -> float:
    """The grid's cell edge on an object whose crop shows ``width_m`` x ``height_m``, metres.

    About the gripper (``cell_size``, the Panda's opening) on large objects; on small ones at
    most 1/``min_cells`` of the longest side, so that a bottle's cap, a drill's grip or a pot's
    handle gets cells of its own; never under ``min_cell`` (a finger pad).
    """
    return float(np.clip(max(width_m, height_m) / min_cells, min_cell, cell_size))


def make_grid(name: str, proposal: ObjectProposal, obs: Observation, plane: SupportPlane | None, *,
              cell_size: float = 0.08, pad: float = 0.12, min_cells: int = 5,
              min_cell: float = 0.025) -> ObjectGrid | None:
    """The gridded crop of ``proposal`` in the view that sees most of it (None if no view does)."""
    vi = proposal.best_view()
    if vi is None:
        return None
    view = obs.views[vi]
    vm = proposal.views[vi]
    u0, v0, u1, v1 = vm.bbox
    pu = max(6, int(pad * (u1 - u0 + 1)))
    pv = max(6, int(pad * (v1 - v0 + 1)))
    u0, v0 = max(0, u0 - pu), max(0, v0 - pv)
    u1, v1 = min(view.width, u1 + pu + 1), min(view.height, v1 + pv + 1)
    R = view.T_base_cam[:3, :3]
    right = R[:, 0]
    # The object's metric size as the crop shows it (its mask's pixel extent at its depth)
    # sets the grid, so that one cell is about one gripper wide on the object.
    z_obj = float(np.median(view.depth[vm.mask])) if vm.num_pixels else 1.0
    bu0, bv0, bu1, bv1 = vm.bbox
    width_m = (bu1 - bu0 + 1) * z_obj / view.camera.fx
    height_m = (bv1 - bv0 + 1) * z_obj / view.camera.fy
    edge = cell_edge(width_m, height_m, cell_size, min_cells, min_cell)
    cols = _cells_for(width_m, edge)
    rows = _cells_for(height_m, edge)
    crop = np.ascontiguousarray(view.color[v0:v1, u0:u1])
    scale = max(1.0, MIN_CROP_SIDE / min(crop.shape[:2]))
    plain = cv2.resize(crop, (int(round(crop.shape[1] * scale)), int(round(crop.shape[0] * scale))),
                       interpolation=cv2.INTER_CUBIC) if scale > 1 else crop.copy()
    # The object's own pixels, their 3-D points and their cells.
    mv, mu = np.nonzero(vm.mask[v0:v1, u0:u1])
    z = view.depth[v0 + mv, u0 + mu]
    cam_pts = view.camera.backproject_pixels(u0 + mu, v0 + mv, z)
    pts = apply(view.T_base_cam, cam_pts)
    w, h = u1 - u0, v1 - v0
    col = np.minimum((mu * cols) // w, cols - 1)
    row = np.minimum((mv * rows) // h, rows - 1)
    height = plane.height(pts) if plane is not None else pts[:, 2]
    axis_xy = proposal.center[:2]
    minor = proposal.axes[:, 1]
    cells, cell_points = [], {}
    for r in range(rows):
        for c in range(cols):
            label = str(r * cols + c + 1)
            sel = (row == r) & (col == c)
            p = pts[sel]
            cell_points[label] = p
            if len(p):
                centre = p.mean(axis=0)
                geom = CellGeometry(label, r, c, int(sel.sum()), centre, float(height[sel].max()),
                                    float(height[sel].min()), float(np.linalg.norm(centre[:2] - axis_xy)),
                                    float(np.ptp(p @ minor)), float(abs((centre - proposal.center) @ minor)))
            else:
                geom = CellGeometry(label, r, c, 0, np.full(3, np.nan), float("nan"), float("nan"),
                                    float("nan"), float("nan"))
            cells.append(geom)
    grid = ObjectGrid(name=name, proposal=proposal.id, view=vi, box=(u0, v0, u1, v1), rows=rows, cols=cols,
                      scale=scale, image=plain, plain=plain, cells=tuple(cells), cell_points=cell_points,
                      image_right_in_base=right.copy(), camera=view.camera, T_base_cam=view.T_base_cam,
                      plane=plane)
    return ObjectGrid(**{**grid.__dict__, "image": draw_grid(grid)})


def draw_grid(grid: ObjectGrid) -> np.ndarray:
    """The crop with the grid lines and each cell's number (what the reasoner is shown)."""
    img = grid.plain.copy()
    h, w = img.shape[:2]
    thick = max(1, int(round(min(h, w) / 250)))
    for k in range(1, grid.cols):
        x = int(round(k * w / grid.cols))
        cv2.line(img, (x, 0), (x, h - 1), (255, 255, 255), thick + 1, cv2.LINE_AA)
        cv2.line(img, (x, 0), (x, h - 1), (0, 0, 0), thick, cv2.LINE_AA)
    for k in range(1, grid.rows):
        y = int(round(k * h / grid.rows))
        cv2.line(img, (0, y), (w - 1, y), (255, 255, 255), thick + 1, cv2.LINE_AA)
        cv2.line(img, (0, y), (w - 1, y), (0, 0, 0), thick, cv2.LINE_AA)
    fs = max(0.4, min(h / grid.rows, w / grid.cols) / 90)
    for cell in grid.cells:
        x0, y0, x1, y1 = grid.cell_rect(cell.label)
        (tw, th), _ = cv2.getTextSize(cell.label, cv2.FONT_HERSHEY_SIMPLEX, fs, 2)
        org = (x0 + 4, y0 + th + 4)
        cv2.rectangle(img, (org[0] - 2, org[1] - th - 3), (org[0] + tw + 2, org[1] + 4), (255, 255, 255), -1)
        cv2.putText(img, cell.label, org, cv2.FONT_HERSHEY_SIMPLEX, fs, (0, 0, 0), 2, cv2.LINE_AA)
    return img


def mark_cells(grid: ObjectGrid, left: list[str], right: list[str]) -> np.ndarray:
    """The grid image with the chosen cells outlined: left hand blue, right hand red."""
    img = grid.image.copy()
    t = max(2, int(round(min(img.shape[:2]) / 80)))
    for labels, color in ((left, LEFT_COLOR), (right, RIGHT_COLOR)):
        for lab in labels:
            if str(lab) not in grid.cell_points:
                continue
            x0, y0, x1, y1 = grid.cell_rect(str(lab))
            overlay = img.copy()
            cv2.rectangle(overlay, (x0, y0), (x1 - 1, y1 - 1), color, -1)
            img = cv2.addWeighted(overlay, 0.25, img, 0.75, 0)
            cv2.rectangle(img, (x0 + t // 2, y0 + t // 2), (x1 - 1 - t // 2, y1 - 1 - t // 2), color, t)
    return img
