r"""Optimal experiment grids from the velocity-error bound (paper §3.2-3.3, eqs. 12-15).

A flight of duration :math:`\tau` between two bounces measured with position error
:math:`\Delta x` and timing error :math:`\Delta\tau` gives a velocity error bounded by
eq. 13, with the chord :math:`\|\vec x_1-\vec x_0\|` bounded by the grid diagonal
:math:`\sqrt2 L`:

.. math::

    \|\Delta\vec v\| \le \underbrace{\frac{2\Delta x}{\tau}}_{\epsilon_{position}}
    + \underbrace{\frac{g\Delta\tau}{2}}_{\epsilon_{vertical}}
    + \underbrace{\frac{\sqrt2 L\Delta\tau}{\tau^2}}_{\epsilon_{horizontal}}, \qquad
    \Delta x = \frac{L}{n}.

Balancing :math:`\epsilon_{position} = \epsilon_{horizontal}` gives
:math:`n = \sqrt2/\epsilon_r` (eq. 14, :math:`\epsilon_r = \Delta\tau/\tau`), and
:math:`\epsilon_{horizontal} = \epsilon_{vertical}` gives :math:`L = g\tau^2/(2\sqrt2)` (eq. 15;
the text says :math:`\epsilon_{planar} = \epsilon_{vertical}`, which would halve L: erratum 1).
At 30 fps and :math:`\tau = 1` s: n = 42.43, L = 3.468 m, every term 0.1635 m/s and the bound
0.4905 m/s (the paper prints 0.32: erratum 2).

With AprilTag rectification the position error no longer comes from the cell count but from
the overhead camera's ground sampling distance (GSD) and its sub-pixel localisation error;
:func:`design_camera_grid` balances that model instead. See ``docs/grid-design.md``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from hitme.ballistics import G_STANDARD, velocity_error_bound, velocity_error_bound_strict
from hitme.limits import CAMERA_HEIGHT, check_metres

SQRT2 = math.sqrt(2.0)

NICE_MANTISSAS = (1.0, 2.0, 2.5, 5.0)
"""Printable cell sizes: 1, 2, 2.5 and 5 times a power of ten metres (10 cm, 5 cm, 2.5 cm...)."""


@dataclass(frozen=True)
class GridTerms:
    """The error budget of one grid (eq. 13), all velocities in m/s.

    Attributes
    ----------
    size_m : float
        Grid side L.
    cells : float
        Cells per side n (not whole at the optimum).
    cell_m : float
        Cell size L / n.
    position_error_m : float
        The bounce-point error :math:`\\Delta x` used in eq. 13 (L / n, or a measured value).
    eps_position_mps, eps_vertical_mps, eps_horizontal_mps : float
        The three terms of eq. 13.
    bound_mps : float
        Their sum, eq. 13 as the paper writes it.
    bound_worst_case_mps : float
        A bound that truly dominates every error inside the perturbation box: the position
        term is :math:`2\\sqrt2\\Delta x/(\\tau-\\Delta\\tau)` (erratum 3) and the timing terms use
        :math:`1/(\\tau(\\tau-\\Delta\\tau))`, exact for finite rather than infinitesimal
        :math:`\\Delta\\tau`.
    relative_error : float
        ``bound_mps`` over the throw speed.
    """

    size_m: float
    cells: float
    cell_m: float
    position_error_m: float
    eps_position_mps: float
    eps_vertical_mps: float
    eps_horizontal_mps: float
    bound_mps: float
    bound_worst_case_mps: float
    relative_error: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class DesignInputs:
    """What every design shares.

    Attributes
    ----------
    flight_time_s : float
        Nominal flight time between bounces :math:`\\tau`.
    timing_error_s : float
        :math:`\\Delta\\tau`, 1/fps unless a sub-frame timing error is given.
    g : float
        Gravity, m/s^2.
    throw_speed_mps : float
        Speed used for the relative error (§3.3 quotes 3 m/s).
    """

    flight_time_s: float = 1.0
    timing_error_s: float = 1.0 / 30.0
    g: float = G_STANDARD
    throw_speed_mps: float = 3.0

    def __post_init__(self) -> None:
        for name in ("flight_time_s", "timing_error_s", "g", "throw_speed_mps"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if self.timing_error_s >= self.flight_time_s:
            raise ValueError(
                f"timing_error_s ({self.timing_error_s}) must be smaller than flight_time_s "
                f"({self.flight_time_s})"
            )

    @property
    def relative_timing_error(self) -> float:
        """:math:`\\epsilon_r = \\Delta\\tau/\\tau`."""
        return self.timing_error_s / self.flight_time_s


def error_terms(
    size_m: float, position_error_m: float, inputs: DesignInputs
) -> tuple[float, float, float]:
    r"""The three terms of eq. 13 for a grid of side ``size_m``.

    Eq. 12's terms (:func:`hitme.ballistics.velocity_error_bound`) with the chord at its
    largest on the grid, the diagonal :math:`\sqrt2 L`.

    Returns
    -------
    eps_position, eps_vertical, eps_horizontal : float
        :math:`2\Delta x/\tau`, :math:`g\Delta\tau/2`, :math:`\sqrt2 L\Delta\tau/\tau^2`.

    Examples
    --------
    >>> [round(e, 4) for e in error_terms(4.0, 0.1, DesignInputs())]
    [0.2, 0.1635, 0.1886]
    """
    tau, dtau = inputs.flight_time_s, inputs.timing_error_s
    terms = velocity_error_bound(SQRT2 * size_m, tau, position_error_m, dtau, inputs.g)
    return float(terms[0]), float(terms[1]), float(terms[2])


def worst_case_bound(size_m: float, position_error_m: float, inputs: DesignInputs) -> float:
    r"""A strict bound on :math:`\|\Delta\vec v\|` over the whole perturbation box.

    :func:`hitme.ballistics.velocity_error_bound_strict` (erratum 3) with the chord at its
    largest on the grid, the diagonal :math:`\sqrt2 L`:

    .. math::

        \|\Delta\vec v\| \le \frac{2\sqrt2\Delta x}{\tau - \Delta\tau}
        + \frac{g\Delta\tau}{2} + \frac{\sqrt2 L\Delta\tau}{\tau(\tau - \Delta\tau)}.

    Examples
    --------
    >>> round(worst_case_bound(4.0, 0.1, DesignInputs()), 4)
    0.6512
    """
    return float(velocity_error_bound_strict(SQRT2 * size_m, inputs.flight_time_s,
                                             position_error_m, inputs.timing_error_s, inputs.g))


def optimal_cells(inputs: DesignInputs) -> float:
    r"""Cells per side from :math:`\epsilon_{position} = \epsilon_{horizontal}`: eq. 14.

    :math:`n = \sqrt2/\epsilon_r = \sqrt2\,\tau/\Delta\tau`.

    Examples
    --------
    >>> round(optimal_cells(DesignInputs()), 2)
    42.43
    """
    return SQRT2 / inputs.relative_timing_error


def optimal_size(inputs: DesignInputs) -> float:
    r"""Grid side from :math:`\epsilon_{horizontal} = \epsilon_{vertical}`: eq. 15.

    :math:`L = g\tau^2/(2\sqrt2)`, independent of :math:`\Delta\tau` (erratum 1 explains why
    this, and not :math:`\epsilon_{planar} = \epsilon_{vertical}`, yields eq. 15).

    Examples
    --------
    >>> round(optimal_size(DesignInputs()), 3)
    3.468
    """
    return inputs.g * inputs.flight_time_s**2 / (2.0 * SQRT2)


def grid_terms(size_m: float, cells: float, inputs: DesignInputs,
               position_error_m: float | None = None) -> GridTerms:
    """The full error budget of a grid of side ``size_m`` with ``cells`` cells per side.

    Parameters
    ----------
    size_m, cells : float
        L and n (> 0).
    inputs : DesignInputs
    position_error_m : float, optional
        A measured bounce-point error replacing the paper's :math:`\\Delta x = L/n`.

    Examples
    --------
    >>> round(grid_terms(4.0, 40, DesignInputs()).bound_mps, 3)   # the paper's grid
    0.552
    """
    if not (size_m > 0 and cells > 0):
        raise ValueError(f"size_m and cells must be > 0, got {size_m!r}, {cells!r}")
    cell_m = size_m / cells
    dx = cell_m if position_error_m is None else position_error_m
    if not (math.isfinite(dx) and dx >= 0):
        raise ValueError(f"position_error_m must be a finite number >= 0, got {dx!r}")
    e_pos, e_vert, e_hor = error_terms(size_m, dx, inputs)
    bound = e_pos + e_vert + e_hor
    return GridTerms(
        size_m=size_m,
        cells=cells,
        cell_m=cell_m,
        position_error_m=dx,
        eps_position_mps=e_pos,
        eps_vertical_mps=e_vert,
        eps_horizontal_mps=e_hor,
        bound_mps=bound,
        bound_worst_case_mps=worst_case_bound(size_m, dx, inputs),
        relative_error=bound / inputs.throw_speed_mps,
    )


def nice_cell_size(cell_m: float) -> float:
    """The printable cell size (1, 2, 2.5 or 5 x 10^k m) nearest to ``cell_m`` in log scale.

    Examples
    --------
    >>> nice_cell_size(0.0817)
    0.1
    >>> nice_cell_size(0.0123)
    0.01
    """
    if not (math.isfinite(cell_m) and cell_m > 0):
        raise ValueError(f"cell_m must be a finite number > 0, got {cell_m!r}")
    k = math.floor(math.log10(cell_m))
    candidates = [m * 10.0**e for e in (k - 1, k, k + 1) for m in NICE_MANTISSAS]
    return min(candidates, key=lambda c: abs(math.log(c / cell_m)))


def rounded_grid(size_m: float, cell_m: float) -> tuple[float, int]:
    """A buildable grid near an optimum: whole metres for L, a whole number of printable cells.

    L is rounded *up* to whole metres, so that the optimal flight still fits on the grid; the
    cell size is the nearest printable size (:func:`nice_cell_size`), then n = round(L / cell).
    At 30 fps this gives the paper's own choice, L = 4 m and n = 40.

    Examples
    --------
    >>> rounded_grid(3.468, 0.0817)
    (4.0, 40)
    """
    L = float(max(1, math.ceil(size_m - 1e-9)))
    n = max(1, round(L / nice_cell_size(cell_m)))
    return L, int(n)


@dataclass(frozen=True)
class CameraSpec:
    """The overhead camera of the AprilTag-rectified position-error model.

    Attributes
    ----------
    width_px, height_px : int
        Image size.
    height_m : float
        Camera height above the floor.
    localisation_px : float
        Worst-case sub-pixel localisation error of a bounce point in the image, pixels.
    margin : float
        Fraction of the grid side kept free around it in the image (framing margin).
    fov_deg : float, optional
        The lens's field of view across the image's short side; when omitted the lens is
        assumed chosen to frame the grid exactly (GSD proportional to L).
    """

    width_px: int
    height_px: int
    height_m: float
    localisation_px: float = 0.3
    margin: float = 0.05
    fov_deg: float | None = None

    def __post_init__(self) -> None:
        if self.width_px < 1 or self.height_px < 1:
            raise ValueError(f"camera resolution must be positive, got {self.width_px}x{self.height_px}")
        if not (self.height_m > 0 and self.localisation_px > 0 and self.margin >= 0):
            raise ValueError("camera height and localisation error must be > 0, margin >= 0")
        check_metres(self.height_m, "--camera-height", CAMERA_HEIGHT)
        if self.fov_deg is not None and not (0 < self.fov_deg < 180):
            raise ValueError(f"fov_deg must be in (0, 180), got {self.fov_deg!r}")

    @property
    def short_px(self) -> int:
        return min(self.width_px, self.height_px)

    def footprint_m(self, size_m: float) -> float:
        """Floor length imaged across the short side."""
        if self.fov_deg is None:
            return size_m * (1.0 + 2.0 * self.margin)
        return 2.0 * self.height_m * math.tan(math.radians(self.fov_deg) / 2.0)

    def gsd_m(self, size_m: float) -> float:
        """Ground sampling distance (metres per pixel) at the centre of the view."""
        return self.footprint_m(size_m) / self.short_px

    def required_fov_deg(self, size_m: float) -> float:
        """Field of view across the short side needed to frame the grid from ``height_m``."""
        return math.degrees(2.0 * math.atan(size_m * (1 + 2 * self.margin) / (2 * self.height_m)))


def _check_camera_fits(size_m: float, camera: CameraSpec) -> None:
    if camera.fov_deg is not None and size_m * (1 + 2 * camera.margin) > camera.footprint_m(size_m):
        raise ValueError(
            f"a {size_m:.2f} m grid does not fit the camera's view "
            f"({camera.footprint_m(size_m):.2f} m across at {camera.height_m} m height)"
        )


@dataclass(frozen=True)
class GridDesign:
    """An optimal grid and the practical grid rounded from it.

    Attributes
    ----------
    inputs : DesignInputs
    model : str
        ``"cells"`` (the paper: :math:`\\Delta x = L/n`) or ``"camera"`` (GSD x localisation).
    optimum, rounded : GridTerms
    camera : dict or None
        GSD, field of view and position error of the camera model.
    """

    inputs: DesignInputs
    model: str
    optimum: GridTerms
    rounded: GridTerms
    camera: dict | None = None


def design_grid(inputs: DesignInputs) -> GridDesign:
    """The paper's optimal grid (eqs. 14-15) and its practical rounding.

    Examples
    --------
    >>> d = design_grid(DesignInputs(timing_error_s=1 / 30))
    >>> round(d.optimum.cells, 2), round(d.optimum.size_m, 3), round(d.optimum.bound_mps, 4)
    (42.43, 3.468, 0.4905)
    >>> d.rounded.size_m, d.rounded.cells, round(d.rounded.bound_mps, 3)
    (4.0, 40, 0.552)
    """
    L, n = optimal_size(inputs), optimal_cells(inputs)
    opt = grid_terms(L, n, inputs)
    L_r, n_r = rounded_grid(L, opt.cell_m)
    return GridDesign(inputs, "cells", opt, grid_terms(L_r, n_r, inputs))


def camera_optimal_size(inputs: DesignInputs, camera: CameraSpec) -> float:
    r"""Grid side that balances the planar terms against the vertical one, camera model.

    With :math:`\Delta x = s\,\mathrm{GSD}(L)` the position term is no longer a free design
    variable (there is no n to choose), so the single knob L is set by
    :math:`\epsilon_{position} + \epsilon_{horizontal} = \epsilon_{vertical}`, the balance the
    paper's text states. For a lens framing the grid, :math:`\mathrm{GSD} = L(1+2m)/N`:

    .. math::

        L = \frac{g\Delta\tau/2}{2s(1+2m)/(N\tau) + \sqrt2\Delta\tau/\tau^2};

    for a fixed lens the GSD is a constant and L solves the same balance, capped by the view.

    Examples
    --------
    >>> cam = CameraSpec(1920, 1080, 3.5, localisation_px=0.3)
    >>> round(camera_optimal_size(DesignInputs(), cam), 3)
    3.424
    """
    tau, dtau, g = inputs.flight_time_s, inputs.timing_error_s, inputs.g
    e_vert = 0.5 * g * dtau
    s = camera.localisation_px
    if camera.fov_deg is None:
        k = s * (1.0 + 2.0 * camera.margin) / camera.short_px
        return e_vert / (2.0 * k / tau + SQRT2 * dtau / tau**2)
    e_pos = 2.0 * s * camera.gsd_m(1.0) / tau
    if e_pos >= e_vert:
        raise ValueError(
            "the camera's position error alone exceeds the vertical term: use a finer camera "
            "or a smaller field of view"
        )
    L = (e_vert - e_pos) * tau**2 / (SQRT2 * dtau)
    L_view = camera.footprint_m(1.0) / (1.0 + 2.0 * camera.margin)
    return min(L, L_view)


def design_camera_grid(inputs: DesignInputs, camera: CameraSpec) -> GridDesign:
    """The optimal grid when the bounce-point error comes from an AprilTag-rectified camera.

    The printed cells no longer set the accuracy; the rounded grid keeps eq. 14's cell count
    for the printed lines (they only guide the eye) and takes its position error from the
    camera.
    """
    L = camera_optimal_size(inputs, camera)
    _check_camera_fits(L, camera)
    dx = camera.localisation_px * camera.gsd_m(L)
    n = optimal_cells(inputs)
    opt = grid_terms(L, n, inputs, position_error_m=dx)
    L_r, n_r = rounded_grid(L, L / n)
    if camera.fov_deg is not None and L_r > camera.footprint_m(1.0) / (1 + 2 * camera.margin):
        # Rounding up would leave the view: round down instead, keeping the printed cell size.
        if math.floor(L) < 1:
            raise ValueError(f"the camera's view holds only a {L:.2f} m grid: less than 1 m")
        L_r, n_r = float(math.floor(L)), max(1, round(math.floor(L) * n_r / L_r))
    _check_camera_fits(L_r, camera)
    dx_r = camera.localisation_px * camera.gsd_m(L_r)
    rounded = grid_terms(L_r, n_r, inputs, position_error_m=dx_r)
    info = {
        "resolution_px": [camera.width_px, camera.height_px],
        "height_m": camera.height_m,
        "localisation_px": camera.localisation_px,
        "margin": camera.margin,
        "gsd_m": camera.gsd_m(L),
        "fov_deg": camera.fov_deg if camera.fov_deg is not None else camera.required_fov_deg(L),
        "rounded_gsd_m": camera.gsd_m(L_r),
        "rounded_fov_deg": (
            camera.fov_deg if camera.fov_deg is not None else camera.required_fov_deg(L_r)
        ),
    }
    return GridDesign(inputs, "camera", opt, rounded, info)
