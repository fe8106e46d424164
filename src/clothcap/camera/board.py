"""Calibration boards: parsing a board description, the board's corners, finding them in images.

Board frame (both kinds): corner ``k`` is at ``((k % nx) * square, (k // nx) * square, 0)``
metres, with ``nx`` inner corners per row; x runs along a row, y down the printed board as it is
read, z into the board (away from a viewer of its printed face). Corner 0 is the inner corner
nearest the board's top-left square, which is black. A camera looking at the printed face sees
the board frame with positive handedness, so corner ids are the same in every camera.

Descriptions (``--board``):

    chessboard:NXxNY:SQUARE                     NX x NY inner corners, SQUARE metres
    charuco:SXxSY:SQUARE:MARKER:DICTIONARY      SX x SY squares, ArUco dictionary, e.g. DICT_4X4_50
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from clothcap.errors import ClothcapError

CHESSBOARD_FORM = "chessboard:NXxNY:SQUARE_M (inner corners, metres), e.g. chessboard:9x6:0.025"
CHARUCO_FORM = (
    "charuco:SXxSY:SQUARE_M:MARKER_M:DICTIONARY (squares, metres, ArUco dictionary), "
    "e.g. charuco:7x5:0.04:0.03:DICT_4X4_50"
)


@dataclass(frozen=True)
class Board:
    """A planar calibration board.

    Attributes
    ----------
    kind : {"chessboard", "charuco"}
        The board's kind.
    columns, rows : int
        Inner corners (chessboard) or squares (charuco) along x and y.
    square_m : float, metres
        Side of a square.
    marker_m : float, metres
        Side of an ArUco marker (charuco only).
    dictionary : str
        OpenCV ArUco dictionary name, e.g. ``DICT_4X4_50`` (charuco only).
    """

    kind: str
    columns: int
    rows: int
    square_m: float
    marker_m: float = 0.0
    dictionary: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("chessboard", "charuco"):
            raise ValueError(f"board kind must be chessboard or charuco, not {self.kind!r}")
        lowest = 2 if self.kind == "chessboard" else 3
        if self.columns < lowest or self.rows < lowest or not self.square_m > 0:
            raise ValueError(f"board needs at least {lowest}x{lowest} and a positive square size")
        if self.kind == "chessboard" and (self.columns + self.rows) % 2 == 0:
            # With both counts odd or both even the board looks the same turned by 180 degrees,
            # so two cameras could number its corners differently.
            raise ValueError(
                f"a {self.columns}x{self.rows} chessboard looks the same turned half a turn; "
                "use one odd and one even count of inner corners (e.g. 9x6)"
            )
        if self.kind == "charuco":
            if not 0 < self.marker_m < self.square_m:
                raise ValueError("the marker must be smaller than the square")
            if not hasattr(cv2.aruco, self.dictionary):
                raise ValueError(f"unknown ArUco dictionary {self.dictionary!r}")

    @property
    def corner_grid(self) -> tuple[int, int]:
        """(nx, ny) inner corners along x and y."""
        if self.kind == "chessboard":
            return self.columns, self.rows
        return self.columns - 1, self.rows - 1

    @property
    def n_corners(self) -> int:
        nx, ny = self.corner_grid
        return nx * ny

    @property
    def object_points(self) -> np.ndarray:
        """(n_corners, 3) float, corner positions in the board frame, metres."""
        nx, ny = self.corner_grid
        k = np.arange(nx * ny)
        return np.stack([(k % nx) * self.square_m, (k // nx) * self.square_m, 0.0 * k], axis=1)

    @property
    def squares(self) -> tuple[int, int]:
        """(sx, sy) squares of the printed board."""
        nx, ny = self.corner_grid
        return nx + 1, ny + 1

    def describe(self) -> str:
        """The description string that parses back to this board."""
        if self.kind == "chessboard":
            return f"chessboard:{self.columns}x{self.rows}:{self.square_m:g}"
        return (
            f"charuco:{self.columns}x{self.rows}:{self.square_m:g}:{self.marker_m:g}:"
            f"{self.dictionary}"
        )


@dataclass(frozen=True)
class BoardDetection:
    """Board corners found in one image.

    Attributes
    ----------
    ids : (k,) int
        Corner ids (rows of ``Board.object_points``), increasing.
    pixels : (k, 2) float, pixels
        Positions (OpenCV convention: (0, 0) is the top-left pixel's centre).
    """

    ids: np.ndarray
    pixels: np.ndarray


@dataclass(frozen=True)
class BoardPoses:
    """Board poses, board frame to world.

    Attributes
    ----------
    rotations : (n, 3) float
        Rodrigues vectors, board to world.
    translations : (n, 3) float, metres
        Board to world (where corner 0 is).
    """

    rotations: np.ndarray
    translations: np.ndarray

    def __len__(self) -> int:
        return len(self.rotations)

    def corners(self, board: Board) -> np.ndarray:
        """(n, n_corners, 3) float, the board's corners in the world, metres."""
        R = rotation_matrices(self.rotations)
        return np.einsum("vij,kj->vki", R, board.object_points) + self.translations[:, None]


def parse_board(text: str) -> Board:
    """Parse a board description (the forms are in the module docstring).

    Parameters
    ----------
    text : str
        ``chessboard:NXxNY:SQUARE`` or ``charuco:SXxSY:SQUARE:MARKER:DICTIONARY``; sizes in
        metres; the ``DICT_`` prefix of the dictionary may be left out.

    Returns
    -------
    Board
        The board described.

    Raises
    ------
    ClothcapError
        When the text does not match a form or describes an impossible board; the message
        quotes the form it takes.

    Examples
    --------
    >>> parse_board("chessboard:9x6:0.025").corner_grid
    (9, 6)
    """
    text = text.strip()
    kind, _, rest = text.partition(":")
    kind = kind.lower()
    size = r"(\d+)\s*[xX]\s*(\d+)"
    num = r"([0-9]*\.?[0-9]+(?:[eE][-+]?\d+)?)"
    try:
        if kind == "chessboard":
            m = re.fullmatch(rf"{size}:{num}", rest)
            if not m:
                raise ValueError("does not match the form")
            return Board("chessboard", int(m[1]), int(m[2]), float(m[3]))
        if kind == "charuco":
            m = re.fullmatch(rf"{size}:{num}:{num}:(\w+)", rest)
            if not m:
                raise ValueError("does not match the form")
            name = m[5].upper()
            name = name if name.startswith("DICT_") else f"DICT_{name}"
            return Board("charuco", int(m[1]), int(m[2]), float(m[3]), float(m[4]), name)
    except ValueError as exc:
        form = CHESSBOARD_FORM if kind == "chessboard" else CHARUCO_FORM
        raise ClothcapError(f"board {text!r}: {exc}; the form is {form}") from None
    raise ClothcapError(
        f"board {text!r}: unknown board kind {kind!r}; the forms are {CHESSBOARD_FORM} or "
        f"{CHARUCO_FORM}"
    )


def charuco_board(board: Board) -> cv2.aruco.CharucoBoard:
    """The OpenCV CharucoBoard of a ``charuco`` board (OpenCV >= 4.6 pattern).

    Parameters
    ----------
    board : Board
        A board of kind ``charuco``.

    Returns
    -------
    cv2.aruco.CharucoBoard
        Its squares, square and marker sizes (metres) and ArUco dictionary.

    Raises
    ------
    ValueError
        When ``board`` is a chessboard.
    """
    if board.kind != "charuco":
        raise ValueError(f"{board.describe()} is not a ChArUco board")
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, board.dictionary))
    return cv2.aruco.CharucoBoard(
        (board.columns, board.rows), board.square_m, board.marker_m, dictionary
    )


def board_image(board: Board, px_per_square: int, margin_squares: float = 1.0) -> np.ndarray:
    """The printed board as a grey image with a white margin.

    Parameters
    ----------
    board : Board
        The board to draw.
    px_per_square : int
        Side of one square, pixels.
    margin_squares : float
        Width of the white margin around the squares, in squares (rounded to whole pixels).

    Returns
    -------
    (h, w) uint8
        The image. Board point (x, y) metres is at texture pixel
        ``((x / square + 1 + margin) * px_per_square - 0.5, (y / square + 1 + margin) * ... - 0.5)``
        (pixel centres at integers): the top-left square's corner is at ``margin`` squares.
    """
    sx, sy = board.squares
    margin = int(round(margin_squares * px_per_square))
    w, h = sx * px_per_square, sy * px_per_square
    if board.kind == "chessboard":
        i = np.arange(sx)[None, :]
        j = np.arange(sy)[:, None]
        squares = np.where((i + j) % 2 == 0, 0, 255).astype(np.uint8)
        img = np.repeat(np.repeat(squares, px_per_square, 0), px_per_square, 1)
    else:
        img = charuco_board(board).generateImage((w, h), marginSize=0)
    return cv2.copyMakeBorder(img, margin, margin, margin, margin, cv2.BORDER_CONSTANT, value=255)


def detect_board(board: Board, image: np.ndarray) -> BoardDetection | None:
    """Find the board's corners in one image, to subpixel accuracy.

    Parameters
    ----------
    board : Board
        The board to look for.
    image : (h, w) or (h, w, 3) uint8
        A grey or RGB image.

    Returns
    -------
    BoardDetection or None
        The detection, or None when the board is not found (a chessboard must be seen whole; a
        ChArUco board needs 6 corners that are not on one line).

    Raises
    ------
    ValueError
        When ``image`` is not an (h, w) or (h, w, 3) uint8 array.
    """
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ValueError("image must be an (h, w) or (h, w, 3) uint8 array")
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    if board.kind == "chessboard":
        return _detect_chessboard(board, gray)
    return _detect_charuco(board, gray)


def _detect_chessboard(board: Board, gray: np.ndarray) -> BoardDetection | None:
    nx, ny = board.corner_grid
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    found, corners = cv2.findChessboardCorners(gray, (nx, ny), flags=flags)
    if not found:
        return None
    # OpenCV 5 returns (n, 2); OpenCV 4 returns (n, 1, 2).
    grid = np.asarray(corners, np.float32).reshape(ny, nx, 2)
    spacing = min(
        np.linalg.norm(np.diff(grid, axis=0), axis=2).min(),
        np.linalg.norm(np.diff(grid, axis=1), axis=2).min(),
    )
    # The quad-based detector can put a corner of a steeply turned board on the outer corner
    # of an edge square; the sector-based detector (SB) does not, but is slow on whole images,
    # so it runs on the board's neighbourhood only. Where SB fails (blurred or very oblique
    # boards), the quad-based corners stay.
    lo = np.maximum(np.floor(grid.reshape(-1, 2).min(0) - 2 * spacing), 0).astype(int)
    hi = np.ceil(grid.reshape(-1, 2).max(0) + 2 * spacing).astype(int)
    crop = np.ascontiguousarray(gray[lo[1] : hi[1], lo[0] : hi[0]])
    ok, sb = cv2.findChessboardCornersSB(crop, (nx, ny), flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    if ok:
        grid = (np.asarray(sb, np.float32).reshape(ny, nx, 2) + lo).astype(np.float32)
    # The window of the subpixel search: a third of the shortest corner spacing, so that it
    # never reaches the next corner even on a foreshortened board.
    half = int(np.clip(spacing / 3, 2, 11))
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
    start = grid.reshape(-1, 1, 2)
    refined = cv2.cornerSubPix(gray, start.copy(), (half, half), (-1, -1), criteria)
    if np.any(np.linalg.norm(refined - start, axis=2) > max(0.5 * half, 1.5)):
        return None  # the search slid away from a corner: do not trust this view
    grid = _canonical_order(gray, refined.reshape(ny, nx, 2).astype(np.float64))
    return BoardDetection(np.arange(nx * ny), grid.reshape(-1, 2))


def _canonical_order(gray: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Renumber an (ny, nx, 2) corner grid into the board's own numbering.

    OpenCV may start the grid at any of the four outer corners; the board is seen from its
    printed face (positive handedness) and its top-left square is black, which fixes the order.
    """
    a, b, c = grid[0, 0], grid[0, -1], grid[-1, 0]
    u, v = b - a, c - a
    if u[0] * v[1] - u[1] * v[0] < 0:  # mirrored: x and y swapped handedness
        grid = grid[:, ::-1]
    # Centres of the inner squares; square (i, j) is black when i + j is even.
    centres = 0.25 * (grid[:-1, :-1] + grid[1:, :-1] + grid[:-1, 1:] + grid[1:, 1:])
    blurred = cv2.GaussianBlur(gray, (5, 5), 0)
    values = cv2.remap(
        blurred.astype(np.float32),
        centres[..., 0].astype(np.float32),
        centres[..., 1].astype(np.float32),
        cv2.INTER_LINEAR,
    )
    j, i = np.indices(values.shape)
    sign = np.where((i + j) % 2 == 0, 1.0, -1.0)
    if float(np.sum(sign * values)) > 0:  # the squares that should be black are bright
        grid = grid[::-1, ::-1]
    return grid


def _detect_charuco(board: Board, gray: np.ndarray) -> BoardDetection | None:
    cv_board = charuco_board(board)
    detector = cv2.aruco.CharucoDetector(cv_board)
    corners, ids, _, _ = detector.detectBoard(gray)
    if ids is None or len(ids) < 6:
        return None
    ids = np.asarray(ids).ravel().astype(np.int64)
    pixels = np.asarray(corners, np.float64).reshape(-1, 2)
    # A misread marker puts corners far from where the rest of the board says they are: keep
    # the corners a homography of the board explains to a fifth of a square (lens distortion
    # bends the board less than that over a view).
    plane = board.object_points[ids, :2]
    H, _ = cv2.findHomography(plane, pixels, cv2.RANSAC, 3.0)
    if H is None:
        return None
    square_px = np.sqrt(abs(np.linalg.det(H[:2, :2] / H[2, 2]))) * board.square_m
    fitted = cv2.perspectiveTransform(plane.reshape(-1, 1, 2), H).reshape(-1, 2)
    keep = np.linalg.norm(fitted - pixels, axis=1) < max(2.0, 0.2 * square_px)
    ids, pixels = ids[keep], pixels[keep]
    if len(ids) < 6 or cv_board.checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
        return None
    order = np.argsort(ids)
    return BoardDetection(ids[order], pixels[order])


def rotation_matrices(rvecs: np.ndarray) -> np.ndarray:
    """Rotation matrices of Rodrigues vectors.

    Parameters
    ----------
    rvecs : (n, 3) array_like
        Rodrigues vectors (axis times angle, radians).

    Returns
    -------
    (n, 3, 3) float ndarray
    """
    return Rotation.from_rotvec(np.asarray(rvecs, float).reshape(-1, 3)).as_matrix()
