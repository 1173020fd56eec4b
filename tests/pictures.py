"""What a test can see in a written PNG: that it is not blank and that it has its axes."""
import numpy as np


def _runs(dark: np.ndarray) -> np.ndarray:
    """The longest run of True along each row of ``dark``."""
    best = np.zeros(dark.shape[0], int)
    run = np.zeros(dark.shape[0], int)
    for col in dark.T:
        run = np.where(col, run + 1, 0)
        best = np.maximum(best, run)
    return best


def _groups(flags: np.ndarray) -> int:
    """Groups of consecutive True (one axis line is 2-3 pixels thick)."""
    f = np.r_[False, flags]
    return int(np.sum(f[1:] & ~f[:-1]))


def axis_lines(path: str, share: float = 0.08, least: int = 60) -> tuple[int, int]:
    """The horizontal and vertical straight dark lines of the picture longer than ``share`` of its
    width (height) and than ``least`` pixels (longer than a letter): the axes' spines, a colour
    bar's edges."""
    import matplotlib.image as mpimg
    rgb = mpimg.imread(path)[..., :3]
    dark = rgb.max(axis=2) < 0.04  # a spine's core is black; the grey map's darkest data rarely is
    rows = _runs(dark) > max(share * dark.shape[1], least)
    cols = _runs(dark.T) > max(share * dark.shape[0], least)
    return _groups(rows), _groups(cols)


def check_picture(path: str, panels: int) -> None:
    """A PNG that shows something (not one colour, a fair share of it drawn) and at least the
    spines of ``panels`` boxed axes side by side or stacked (2 panels + 2 lines)."""
    import matplotlib.image as mpimg
    img = mpimg.imread(path)[..., :3]
    assert img.shape[0] >= 300 and img.shape[1] >= 400, img.shape
    drawn = np.any(np.abs(img - img[0, 0]) > 0.1, axis=2).mean()
    assert drawn > 0.03 and img.std() > 0.05, (path, drawn, img.std())
    h, v = axis_lines(path)
    assert h >= 1 and v >= 1 and h + v >= 2 * panels + 2, (path, h, v)  # dark data may merge the lines of one way
