r"""Elliptical agents: the :class:`Ellipse` value object and its vectorised form.

An agent :math:`E_i` is the closed ellipse

.. math::

    E_i = \{x \in \mathbb R^2 : (x - c_i)^\top Q_i^{-1} (x - c_i) \le 1\},
    \qquad Q_i = R(\phi_i)\,\mathrm{diag}(a_i^2, b_i^2)\,R(\phi_i)^\top,

with centre :math:`c_i`, semi-axis :math:`a_i` along the heading
:math:`\phi_i` and :math:`b_i` across it (thesis Section 2.2.1, eqs. 2.1-2.2).
Nothing requires :math:`a_i \ge b_i`: the thesis itself uses
:math:`[a_2, b_2] = [2, 6]` in Section 4.4.

The *support function* :math:`h_i(n) = \max_{x \in E_i} n\cdot x =
n \cdot c_i + \sqrt{n^\top Q_i n}` and the *support point*
:math:`s_i(n) = c_i + Q_i n / \sqrt{n^\top Q_i n}` are the building blocks of
every exact computation in :mod:`optformation.separation` and
:mod:`optformation.tangency`.

Angles are radians everywhere inside the library; degrees appear only in
problem files and on plots.

Every field is validated at construction: a centre must be two finite real
numbers (strings and booleans are refused, as for the axes and the heading),
an axis a finite number > 0.

Examples
--------
>>> e = Ellipse((1.0, 2.0), 3.0, 1.0, heading=math.pi / 2)
>>> e.support_point((0.0, 1.0)).round(12).tolist()
[1.0, 5.0]
>>> E = EllipseArray([[0.0, 0.0], [4.0, 0.0]], [2.0, 1.0], 1.0)
>>> len(E), E[1].a
(2, 1.0)
>>> Ellipse(("1", "2"), 1.0, 1.0)
Traceback (most recent call last):
...
optformation.errors.ValidationError: center=('1', '2'): must contain real numbers, not str '1'

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide, Section 2.2.1
   (the elliptical agent, eqs. 2.1-2.2).
"""

from __future__ import annotations

import math
import numbers
from typing import Any, Iterable, Iterator

import numpy as np

from ._validate import as_array, as_float
from .errors import ValidationError

__all__ = [
    "Ellipse",
    "Circle",
    "EllipseArray",
    "as_ellipse_array",
    "shape_components",
    "support",
    "support_points",
    "boundary_points",
    "contains",
    "broadcast_pair",
]


def _real_array(name: str, value: Any, shape=None) -> np.ndarray:
    """``value`` as a float array of real numbers: strings, booleans, complex
    numbers and non-finite values are rejected with a ValidationError naming
    ``name`` (``numpy.asarray`` alone would turn ``"1"`` and ``True`` into 1.0)."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            if value.dtype.kind != "O":
                raise ValidationError(name, value, f"must contain real numbers, not {value.dtype}")
            _check_real_items(name, value, value.ravel().tolist())
    else:
        _check_real_items(name, value, value)
    return as_array(name, value, shape=shape)


def _check_real_items(name: str, whole: Any, value: Any) -> None:
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ValidationError(name, whole, f"must contain real numbers, not {type(value).__name__} {value!r}")
    if isinstance(value, (list, tuple)):
        for item in value:
            _check_real_items(name, whole, item)
    elif isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            _check_real_items(name, whole, value.ravel().tolist())
    elif isinstance(value, numbers.Number) and not isinstance(value, numbers.Real):
        raise ValidationError(name, whole, f"must contain real numbers, not {type(value).__name__} {value!r}")


def rotation_matrix(angle: float) -> np.ndarray:
    """Return the 2x2 rotation matrix :math:`R(\\phi)`."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def shape_components(a, b, heading):
    r"""Return the entries ``(q11, q12, q22)`` of :math:`Q = R\,\mathrm{diag}(a^2,b^2)R^\top`.

    Vectorised over arrays of equal (broadcastable) shape:

    .. math::

        q_{11} = a^2\cos^2\phi + b^2\sin^2\phi,\quad
        q_{12} = (a^2 - b^2)\cos\phi\sin\phi,\quad
        q_{22} = a^2\sin^2\phi + b^2\cos^2\phi.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c = np.cos(heading)
    s = np.sin(heading)
    a2 = a * a
    b2 = b * b
    q11 = a2 * c * c + b2 * s * s
    q12 = (a2 - b2) * c * s
    q22 = a2 * s * s + b2 * c * c
    return q11, q12, q22


class Ellipse:
    r"""An immutable elliptical agent.

    Parameters
    ----------
    center : array_like, shape (2,)
        Centre :math:`c = (x_0, y_0)`.
    a : float
        Semi-axis along the heading, > 0.
    b : float
        Semi-axis across the heading, > 0 (``a < b`` is allowed).
    heading : float, optional
        Heading angle :math:`\phi` in radians (default 0).

    Raises
    ------
    ValidationError
        A ``ValueError`` naming the field and the value, for a centre that is
        not two finite numbers, a non-positive or non-finite axis, or a
        non-finite heading.

    Notes
    -----
    The boundary is parametrised as in eq. (2.2) of the thesis,

    .. math::

        x(\theta) = c + R(\phi)\,(a\cos\theta,\; b\sin\theta)^\top,
        \qquad \theta\in[0, 2\pi).

    Instances are immutable and hashable; use :meth:`moved`, :meth:`rotated`
    and :meth:`replace` to derive new ones.

    Examples
    --------
    >>> e = Ellipse((0.0, 0.0), 2.0, 1.0, heading=0.0)
    >>> float(e.support((1.0, 0.0)))
    2.0
    """

    __slots__ = ("_center", "_a", "_b", "_heading")

    def __init__(self, center: Any, a: float, b: float, heading: float = 0.0):
        c = np.array(_real_array("center", center, shape=(2,)), dtype=float, copy=True)
        c.setflags(write=False)
        object.__setattr__(self, "_center", c)
        object.__setattr__(self, "_a", as_float("a", a, positive=True))
        object.__setattr__(self, "_b", as_float("b", b, positive=True))
        object.__setattr__(self, "_heading", as_float("heading", heading))

    # -- immutability -------------------------------------------------------
    def __setattr__(self, name, value):  # pragma: no cover - trivial
        raise AttributeError("Ellipse is immutable; use moved(), rotated() or replace()")

    def __delattr__(self, name):  # pragma: no cover - trivial
        raise AttributeError("Ellipse is immutable")

    def __reduce__(self):
        return (Ellipse, (tuple(self._center.tolist()), self._a, self._b, self._heading))

    def __eq__(self, other) -> bool:
        if not isinstance(other, Ellipse):
            return NotImplemented
        return (
            bool(np.array_equal(self._center, other._center))
            and self._a == other._a
            and self._b == other._b
            and self._heading == other._heading
        )

    def __hash__(self) -> int:
        return hash((float(self._center[0]), float(self._center[1]), self._a, self._b, self._heading))

    def __repr__(self) -> str:
        x, y = self._center
        return f"Ellipse(center=({x:.6g}, {y:.6g}), a={self._a:.6g}, b={self._b:.6g}, heading={self._heading:.6g})"

    # -- attributes ---------------------------------------------------------
    @property
    def center(self) -> np.ndarray:
        """Centre, a read-only array of shape (2,)."""
        return self._center

    @property
    def a(self) -> float:
        """Semi-axis along the heading."""
        return self._a

    @property
    def b(self) -> float:
        """Semi-axis across the heading."""
        return self._b

    @property
    def heading(self) -> float:
        """Heading angle in radians."""
        return self._heading

    @property
    def factors(self) -> tuple[float, float, float, float]:
        r"""``(a, b, cos phi, sin phi)``: the factored shape the exact kernels use
        (:math:`Q = R\,\mathrm{diag}(a^2, b^2)R^\top` itself loses thin ellipses
        to cancellation)."""
        return self._a, self._b, math.cos(self._heading), math.sin(self._heading)

    @property
    def is_circle(self) -> bool:
        """True when ``a == b``."""
        return self._a == self._b

    @property
    def rotation(self) -> np.ndarray:
        r"""Rotation :math:`R(\phi)` from the body frame to the world frame."""
        return rotation_matrix(self._heading)

    @property
    def shape_matrix(self) -> np.ndarray:
        r"""Shape matrix :math:`Q = R\,\mathrm{diag}(a^2, b^2)\,R^\top`, so that
        :math:`E = \{x : (x-c)^\top Q^{-1}(x-c) \le 1\}`."""
        q11, q12, q22 = shape_components(self._a, self._b, self._heading)
        return np.array([[q11, q12], [q12, q22]], dtype=float)

    @property
    def inverse_shape_matrix(self) -> np.ndarray:
        r""":math:`Q^{-1} = R\,\mathrm{diag}(a^{-2}, b^{-2})\,R^\top`."""
        R = self.rotation
        return R @ np.diag([1.0 / self._a**2, 1.0 / self._b**2]) @ R.T

    @property
    def conic_matrix(self) -> np.ndarray:
        r"""Symmetric 3x3 matrix :math:`C` with
        :math:`[x, y, 1]\,C\,[x, y, 1]^\top = (x-c)^\top Q^{-1}(x-c) - 1`.

        Negative inside, zero on the boundary, positive outside.
        """
        Qi = self.inverse_shape_matrix
        c = self._center
        C = np.empty((3, 3))
        C[:2, :2] = Qi
        C[:2, 2] = C[2, :2] = -Qi @ c
        C[2, 2] = c @ Qi @ c - 1.0
        return C

    def thesis_coefficient_matrix(self, *, as_printed: bool = False) -> np.ndarray:
        r"""The 3x3 coefficient matrix of eq. (2.1) (also (3.1), (4.1), (5.38)).

        With :math:`A_1 = x_0\cos\phi + y_0\sin\phi`,
        :math:`A_2 = -x_0\sin\phi + y_0\cos\phi`, the thesis prints

        .. math::

            \begin{bmatrix}
            \frac{\cos^2\phi}{a^2}+\frac{\sin^2\phi}{b^2} & \frac{\sin 2\phi}{a^2} & \frac{2A_1\cos\phi}{a^2}\\
            -\frac{\sin 2\phi}{b^2} & \frac{\sin^2\phi}{a^2}+\frac{\cos^2\phi}{b^2} & \frac{2A_1\sin\phi}{a^2}\\
            -\frac{2A_2\sin\phi}{b^2} & \frac{2A_2\cos\phi}{b^2} & \frac{A_1^2}{a^2}+\frac{A_2^2}{b^2}-1
            \end{bmatrix}.

        Parameters
        ----------
        as_printed : bool
            Return the matrix exactly as printed (default False returns the
            corrected one).

        Notes
        -----
        Thesis note: the printed matrix is not symmetric. Its off-diagonal
        quadratic entries are split unevenly but sum to the right
        :math:`xy` coefficient :math:`\sin 2\phi\,(a^{-2} - b^{-2})`, so only the
        quadratic form :math:`[x,y,1]M[x,y,1]^\top` is meaningful.  The linear
        entries, however, carry the wrong sign: read literally, the printed
        form vanishes on the ellipse centred at :math:`-c`, not at :math:`c`.
        The corrected matrix (the default) negates the four linear entries, so
        that its quadratic form equals
        :math:`(x-c)^\top Q^{-1}(x-c) - 1`, i.e. the form of
        :attr:`conic_matrix`, with the same uneven split the thesis uses.
        """
        a, b, phi = self._a, self._b, self._heading
        x0, y0 = self._center
        cp, sp = math.cos(phi), math.sin(phi)
        A1 = x0 * cp + y0 * sp
        A2 = -x0 * sp + y0 * cp
        sign = 1.0 if as_printed else -1.0
        return np.array(
            [
                [cp**2 / a**2 + sp**2 / b**2, math.sin(2 * phi) / a**2, sign * 2 * A1 * cp / a**2],
                [-math.sin(2 * phi) / b**2, sp**2 / a**2 + cp**2 / b**2, sign * 2 * A1 * sp / a**2],
                [-sign * 2 * A2 * sp / b**2, sign * 2 * A2 * cp / b**2, A1**2 / a**2 + A2**2 / b**2 - 1.0],
            ]
        )

    @property
    def bounding_radius(self) -> float:
        """Radius of the smallest centred disc containing the ellipse, ``max(a, b)``."""
        return max(self._a, self._b)

    @property
    def area(self) -> float:
        r"""Area :math:`\pi a b`."""
        return math.pi * self._a * self._b

    # -- geometry -----------------------------------------------------------
    def boundary_points(self, theta: Any) -> np.ndarray:
        r"""Boundary points of eq. (2.2) for an array of parameter angles.

        .. math::

            x = a\cos\theta\cos\phi - b\sin\theta\sin\phi + x_0,\quad
            y = a\cos\theta\sin\phi + b\sin\theta\cos\phi + y_0.

        Returns an array of shape ``theta.shape + (2,)``.
        """
        return boundary_points(self, theta)

    def normals(self, theta: Any) -> np.ndarray:
        r"""Outward unit normals at the boundary points :math:`x(\theta)`:
        :math:`n \propto R(\phi)\,(\cos\theta / a, \sin\theta / b)`."""
        theta = np.asarray(theta, dtype=float)
        u = np.cos(theta) / self._a
        v = np.sin(theta) / self._b
        R = self.rotation
        nx = R[0, 0] * u + R[0, 1] * v
        ny = R[1, 0] * u + R[1, 1] * v
        nrm = np.hypot(nx, ny)
        return np.stack([nx / nrm, ny / nrm], axis=-1)

    def parameter_of_normal(self, n: Any) -> np.ndarray:
        r"""Parameter angle :math:`\theta` of the boundary point with outward normal ``n``.

        With :math:`(u, v) = R(\phi)^\top n`, :math:`\theta = \operatorname{atan2}(b v, a u)`.
        """
        n = np.asarray(n, dtype=float)
        R = self.rotation
        u = R[0, 0] * n[..., 0] + R[1, 0] * n[..., 1]
        v = R[0, 1] * n[..., 0] + R[1, 1] * n[..., 1]
        return np.arctan2(self._b * v, self._a * u)

    def level(self, points: Any) -> np.ndarray:
        r"""Value of :math:`(x-c)^\top Q^{-1}(x-c)` at ``points`` (shape ``(..., 2)``):
        < 1 inside, 1 on the boundary, > 1 outside."""
        p = np.asarray(points, dtype=float)
        if p.shape[-1:] != (2,):
            raise ValidationError("points", points, "must have a last dimension of size 2")
        d = p - self._center
        R = self.rotation
        u = R[0, 0] * d[..., 0] + R[1, 0] * d[..., 1]
        v = R[0, 1] * d[..., 0] + R[1, 1] * d[..., 1]
        return (u / self._a) ** 2 + (v / self._b) ** 2

    def contains(self, points: Any, *, tol: float = 0.0) -> np.ndarray:
        """Boolean array: which of ``points`` (shape ``(..., 2)``) lie in the closed
        ellipse, i.e. have :meth:`level` ``<= 1 + tol``."""
        return self.level(points) <= 1.0 + tol

    def support(self, n: Any) -> np.ndarray:
        r"""Support function :math:`h(n) = n\cdot c + \sqrt{n^\top Q n}` for
        directions ``n`` of shape ``(..., 2)`` (not necessarily unit)."""
        return support(self, n)

    def support_point(self, n: Any) -> np.ndarray:
        r"""Support point :math:`s(n) = c + Q n/\sqrt{n^\top Q n}`, the boundary
        point with outward normal ``n``."""
        return support_points(self, n)

    # -- derived ellipses ---------------------------------------------------
    def moved(self, displacement: Any) -> "Ellipse":
        """A copy translated by ``displacement`` (shape (2,))."""
        d = _real_array("displacement", displacement, shape=(2,))
        return Ellipse(self._center + d, self._a, self._b, self._heading)

    def rotated(self, angle: float) -> "Ellipse":
        """A copy rotated about its own centre by ``angle`` radians."""
        angle = as_float("angle", angle)
        return Ellipse(self._center, self._a, self._b, self._heading + angle)

    def scaled(self, factor: float) -> "Ellipse":
        """A copy with both semi-axes multiplied by ``factor`` (> 0), same centre."""
        factor = as_float("factor", factor, positive=True)
        return Ellipse(self._center, self._a * factor, self._b * factor, self._heading)

    def replace(self, *, center=None, a=None, b=None, heading=None) -> "Ellipse":
        """A copy with the given attributes replaced."""
        return Ellipse(
            self._center if center is None else center,
            self._a if a is None else a,
            self._b if b is None else b,
            self._heading if heading is None else heading,
        )


def Circle(center: Any, r: float) -> Ellipse:
    """A circular agent: the ellipse with ``a == b == r`` and heading 0."""
    r = as_float("r", r, positive=True)
    return Ellipse(center, r, r, 0.0)


class EllipseArray:
    r"""Many ellipses as arrays, in the spirit of shapely 2.x.

    Parameters
    ----------
    centers : array_like, shape (n, 2)
    a, b : array_like, shape (n,) or scalar
        Semi-axes (> 0), broadcast to ``(n,)``.
    headings : array_like, shape (n,) or scalar, optional
        Headings in radians (default 0).

    Notes
    -----
    Instances are immutable: the arrays are read-only and methods return new
    arrays.  Indexing with an int returns an :class:`Ellipse`, with a slice or
    index array a new :class:`EllipseArray`.
    """

    __slots__ = ("_centers", "_a", "_b", "_headings", "_q", "_f")

    def __init__(self, centers: Any, a: Any, b: Any, headings: Any = 0.0):
        if self._init_fast(centers, a, b, headings):
            return
        # copy: freezing the caller's array (in _set) would be a side effect
        c = np.array(_real_array("centers", centers), dtype=float, copy=True)
        if c.ndim == 1 and c.shape == (2,):
            c = c[None, :]
        if c.ndim != 2 or c.shape[1] != 2:
            raise ValidationError("centers", centers, f"must have shape (n, 2), got {c.shape}")
        n = c.shape[0]
        av = self._broadcast("a", a, n)
        bv = self._broadcast("b", b, n)
        hv = self._broadcast("headings", headings, n)
        if not np.all(av > 0):
            raise ValidationError("a", a, "must contain only values > 0")
        if not np.all(bv > 0):
            raise ValidationError("b", b, "must contain only values > 0")
        self._set(c, av, bv, hv)

    def _set(self, c, a, b, h) -> None:
        """Freeze and store valid arrays (centres ``(n, 2)``, semi-axes and headings ``(n,)``)."""
        for arr in (c, a, b, h):
            arr.setflags(write=False)
        object.__setattr__(self, "_centers", c)
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_b", b)
        object.__setattr__(self, "_headings", h)
        object.__setattr__(self, "_q", None)
        object.__setattr__(self, "_f", None)

    def _init_fast(self, centers, a, b, headings) -> bool:
        """The constructor for valid float64 arrays (what the package passes on every step), with
        the validation in a few numpy calls; False (nothing set) for anything else, which the full
        validation then handles and names."""
        f8 = np.float64
        if not (type(centers) is np.ndarray and centers.dtype == f8 and centers.ndim == 2 and centers.shape[1] == 2):
            return False
        n = centers.shape[0]
        fields = []
        for v in (a, b, headings):
            if type(v) is np.ndarray and v.dtype == f8 and v.shape == (n,):
                fields.append(np.array(v))
            elif (type(v) is float or type(v) is int) and math.isfinite(v):
                fields.append(np.full(n, float(v)))
            else:
                return False
        av, bv, hv = fields
        if n:
            # finite everywhere (NaN fails every comparison) and a, b > 0
            every = np.concatenate((centers.ravel(), av, bv, hv))
            if not (np.abs(every).max() < np.inf and av.min() > 0 and bv.min() > 0):
                return False
        self._set(np.array(centers), av, bv, hv)
        return True

    @staticmethod
    def _broadcast(name: str, value: Any, n: int) -> np.ndarray:
        arr = _real_array(name, value)
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        elif arr.shape != (n,):
            raise ValidationError(name, value, f"must be a scalar or have shape ({n},), got {arr.shape}")
        return np.array(arr, dtype=float, copy=True)

    def __setattr__(self, name, value):  # pragma: no cover - trivial
        raise AttributeError("EllipseArray is immutable")

    def __reduce__(self):
        return (EllipseArray, (np.array(self._centers), np.array(self._a), np.array(self._b), np.array(self._headings)))

    @classmethod
    def from_ellipses(cls, ellipses: Iterable[Ellipse]) -> "EllipseArray":
        """Build from a sequence of :class:`Ellipse`."""
        items = list(ellipses)
        for k, e in enumerate(items):
            if not isinstance(e, Ellipse):
                raise ValidationError(f"ellipses[{k}]", e, "must be an Ellipse")
        if not items:
            return cls(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0))
        return cls(
            np.array([e.center for e in items]),
            np.array([e.a for e in items]),
            np.array([e.b for e in items]),
            np.array([e.heading for e in items]),
        )

    # -- container protocol -------------------------------------------------
    def __len__(self) -> int:
        return self._centers.shape[0]

    def __iter__(self) -> Iterator[Ellipse]:
        for k in range(len(self)):
            yield self[k]

    def __getitem__(self, key):
        if isinstance(key, (int, np.integer)):
            k = int(key)
            return Ellipse(self._centers[k], self._a[k], self._b[k], self._headings[k])
        c, a, b, h = self._centers[key], self._a[key], self._b[key], self._headings[key]
        if c.ndim == 2 and a.ndim == 1 and c.shape[0] == a.shape[0]:
            # entries of a valid array are valid: frozen (fancy indexing copies, a slice is a view of frozen data)
            out = object.__new__(EllipseArray)
            out._set(c, a, b, h)
            return out
        return EllipseArray(c, a, b, h)

    def __repr__(self) -> str:
        return f"EllipseArray(n={len(self)})"

    def __eq__(self, other) -> bool:
        if not isinstance(other, EllipseArray):
            return NotImplemented
        return all(
            np.array_equal(x, y)
            for x, y in (
                (self._centers, other._centers),
                (self._a, other._a),
                (self._b, other._b),
                (self._headings, other._headings),
            )
        )

    __hash__ = None  # type: ignore[assignment]

    # -- attributes ---------------------------------------------------------
    @property
    def centers(self) -> np.ndarray:
        """Centres, read-only ``(n, 2)``."""
        return self._centers

    @property
    def a(self) -> np.ndarray:
        return self._a

    @property
    def b(self) -> np.ndarray:
        return self._b

    @property
    def headings(self) -> np.ndarray:
        return self._headings

    @property
    def q(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shape-matrix entries ``(q11, q12, q22)``, each ``(n,)`` (cached)."""
        if self._q is None:
            object.__setattr__(self, "_q", shape_components(self._a, self._b, self._headings))
        return self._q

    @property
    def factors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Factored shapes ``(a, b, cos heading, sin heading)``, each ``(n,)`` (cached):
        what the exact kernels of :mod:`optformation.separation` use."""
        if self._f is None:
            object.__setattr__(self, "_f", (self._a, self._b, np.cos(self._headings), np.sin(self._headings)))
        return self._f

    @property
    def shape_matrices(self) -> np.ndarray:
        """Shape matrices ``(n, 2, 2)``."""
        q11, q12, q22 = self.q
        return np.stack([np.stack([q11, q12], -1), np.stack([q12, q22], -1)], -2)

    @property
    def bounding_radii(self) -> np.ndarray:
        """``max(a, b)`` per ellipse."""
        return np.maximum(self._a, self._b)

    @property
    def areas(self) -> np.ndarray:
        return np.pi * self._a * self._b

    # -- derived ------------------------------------------------------------
    def with_centers(self, centers: Any) -> "EllipseArray":
        """Same shapes and headings at new centres ``(n, 2)``."""
        return EllipseArray(centers, self._a, self._b, self._headings)

    def with_headings(self, headings: Any) -> "EllipseArray":
        """Same shapes and centres with new headings ``(n,)``."""
        return EllipseArray(self._centers, self._a, self._b, headings)

    def moved(self, displacements: Any) -> "EllipseArray":
        """Translate by ``displacements`` of shape ``(n, 2)`` or ``(2,)``."""
        d = _real_array("displacements", displacements)
        return EllipseArray(self._centers + d, self._a, self._b, self._headings)

    def rotated(self, angles: Any) -> "EllipseArray":
        """Rotate each ellipse about its centre by ``angles`` (radians, ``(n,)`` or scalar)."""
        d = _real_array("angles", angles)
        return EllipseArray(self._centers, self._a, self._b, self._headings + d)

    def support(self, n: Any) -> np.ndarray:
        """Support function; ``n`` broadcasts against ``(len(self), 2)``."""
        return support(self, n)

    def support_points(self, n: Any) -> np.ndarray:
        return support_points(self, n)

    def boundary_points(self, theta: Any) -> np.ndarray:
        return boundary_points(self, theta)

    def contains(self, points: Any, *, tol: float = 0.0) -> np.ndarray:
        return contains(self, points, tol=tol)


def as_ellipse_array(obj: Any, name: str = "ellipses") -> EllipseArray:
    """Coerce an :class:`EllipseArray`, an :class:`Ellipse` or a sequence of
    :class:`Ellipse` to an :class:`EllipseArray`."""
    if isinstance(obj, EllipseArray):
        return obj
    if isinstance(obj, Ellipse):
        return EllipseArray.from_ellipses([obj])
    if isinstance(obj, (list, tuple)):
        if not all(isinstance(e, Ellipse) for e in obj):
            raise ValidationError(name, obj, "must be a sequence of Ellipse")
        return EllipseArray.from_ellipses(obj)
    raise ValidationError(name, obj, "must be an Ellipse, a sequence of Ellipse or an EllipseArray")


# ---------------------------------------------------------------------------
# Vectorised functions over Ellipse / EllipseArray
# ---------------------------------------------------------------------------

def _raw(e) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(centers, a, b, headings)`` arrays for an Ellipse or EllipseArray."""
    if isinstance(e, Ellipse):
        return e.center, np.float64(e.a), np.float64(e.b), np.float64(e.heading)
    if isinstance(e, EllipseArray):
        return e.centers, e.a, e.b, e.headings
    e = as_ellipse_array(e)
    return e.centers, e.a, e.b, e.headings


def _q_of(e):
    if isinstance(e, EllipseArray):
        return e.q
    c, a, b, h = _raw(e)
    return shape_components(a, b, h)


def support(e, n: Any) -> np.ndarray:
    r"""Support function :math:`h(n) = n\cdot c + \sqrt{n^\top Q n}`.

    Parameters
    ----------
    e : Ellipse or EllipseArray
    n : array_like, shape (..., 2)
        Directions, broadcast against the centres.
    """
    c, *_ = _raw(e)
    q11, q12, q22 = _q_of(e)
    n = np.asarray(n, dtype=float)
    nx, ny = n[..., 0], n[..., 1]
    return nx * c[..., 0] + ny * c[..., 1] + np.sqrt(q11 * nx * nx + 2 * q12 * nx * ny + q22 * ny * ny)


def support_points(e, n: Any) -> np.ndarray:
    r"""Support points :math:`s(n) = c + Q n/\sqrt{n^\top Q n}` (outward normal ``n``)."""
    c, *_ = _raw(e)
    q11, q12, q22 = _q_of(e)
    n = np.asarray(n, dtype=float)
    nx, ny = n[..., 0], n[..., 1]
    qx = q11 * nx + q12 * ny
    qy = q12 * nx + q22 * ny
    h = np.sqrt(nx * qx + ny * qy)
    return np.stack([c[..., 0] + qx / h, c[..., 1] + qy / h], axis=-1)


def boundary_points(e, theta: Any) -> np.ndarray:
    r"""Boundary points of eq. (2.2).

    For an :class:`Ellipse`, ``theta`` of any shape gives ``theta.shape + (2,)``.
    For an :class:`EllipseArray` of length n, ``theta`` broadcasts against
    ``(n,)`` (pass ``theta[None, :]`` with centres ``[:, None]``-style shapes
    via ``theta`` of shape ``(n, k)`` to get ``(n, k, 2)``).
    """
    c, a, b, h = _raw(e)
    theta = np.asarray(theta, dtype=float)
    if isinstance(e, EllipseArray) and theta.ndim >= 1 and theta.shape[0] == len(e) and theta.ndim == 2:
        a_, b_, h_ = a[:, None], b[:, None], h[:, None]
        cx, cy = c[:, 0:1], c[:, 1:2]
    else:
        a_, b_, h_ = a, b, h
        cx, cy = c[..., 0], c[..., 1]
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(h_), np.sin(h_)
    x = a_ * ct * cp - b_ * st * sp + cx
    y = a_ * ct * sp + b_ * st * cp + cy
    return np.stack([x, y], axis=-1)


def contains(e, points: Any, *, tol: float = 0.0) -> np.ndarray:
    """Which points lie in the closed ellipse(s); broadcasting as in :func:`support`."""
    c, a, b, h = _raw(e)
    p = np.asarray(points, dtype=float)
    d = p - c
    cp, sp = np.cos(h), np.sin(h)
    u = cp * d[..., 0] + sp * d[..., 1]
    v = -sp * d[..., 0] + cp * d[..., 1]
    return (u / a) ** 2 + (v / b) ** 2 <= 1.0 + tol


def broadcast_pair(e1, e2) -> tuple["EllipseArray", "EllipseArray"]:
    """Broadcast two Ellipse/EllipseArray arguments (fields ``e1``, ``e2``) to equal-length arrays.

    One of them may have length 1; otherwise the lengths must agree
    (:class:`~optformation.errors.ValidationError` naming ``e2``).
    """
    A = as_ellipse_array(e1, "e1")
    B = as_ellipse_array(e2, "e2")
    if len(A) != len(B):
        if len(A) == 1:
            A = EllipseArray(np.repeat(A.centers, len(B), 0), A.a[0], A.b[0], A.headings[0])
        elif len(B) == 1:
            B = EllipseArray(np.repeat(B.centers, len(A), 0), B.a[0], B.b[0], B.headings[0])
        else:
            raise ValidationError("e2", f"<{len(B)} ellipses>", f"must have the same length as e1 ({len(A)}) or length 1")
    return A, B
