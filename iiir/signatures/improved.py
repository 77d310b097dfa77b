"""The improved recognizer: rotation-, start-point-, scale- and mirror-free signatures
compared by FFT cross-correlation, then DTW and Procrustes, with a calibrated reject."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from dtaidistance import dtw_ndim

from iiir.signatures.blobs import Blob
from iiir.signatures.result import TARGET_VOID, Recognition

#: The improved signature: contour points, triangle-area scales (shares of the contour), and
#: the weight of the centroid-distance channel.
IMPROVED_POINTS, TAR_SCALES, RADIUS_WEIGHT = 128, (8, 16, 32), 1.5

#: The improved recognizer's stages: templates screened by the correlation bound, the nearest
#: by correlation and of other objects compared by DTW within a band of points.
SCREENED, CANDIDATES, OTHER_CANDIDATES, DTW_WINDOW = 96, 24, 8, 8


#: The Procrustes distance's weight beside the DTW distance (each over its typical value).
PROCRUSTES_WEIGHT = 0.5


def resample_outline(blob: Blob, n: int = IMPROVED_POINTS) -> np.ndarray:
    """(n, 2): the outline resampled to n points equally spaced along its length."""
    c = blob.contour
    closed = np.vstack([c, c[:1]])
    d = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))]
    t = np.linspace(0.0, d[-1], n, endpoint=False)
    return np.column_stack([np.interp(t, d, closed[:, 0]), np.interp(t, d, closed[:, 1])])


def improved_signature(blob: Blob, n: int = IMPROVED_POINTS) -> np.ndarray:
    """(1 + scales, n): the centroid-distance signature (over its mean, weighted) and the
    triangle-area signatures (over their largest) of the outline resampled to n points by arc
    length."""
    P = resample_outline(blob, n)
    r = np.linalg.norm(P - blob.centroid, axis=1)
    rows = [RADIUS_WEIGHT * r / r.mean()]
    for frac in TAR_SCALES:
        s = max(1, n // frac)
        a, b = np.roll(P, s, axis=0), np.roll(P, -s, axis=0)
        area = 0.5 * (
            (a[:, 0] - P[:, 0]) * (b[:, 1] - P[:, 1]) - (b[:, 0] - P[:, 0]) * (a[:, 1] - P[:, 1])
        )
        rows.append(area / (np.abs(area).max() + 1e-12))
    return np.stack(rows)


def outline_shape(blob: Blob, n: int = IMPROVED_POINTS) -> np.ndarray:
    """(n,) complex: the resampled outline as x + iy about its mean, of unit norm (position
    and scale removed), for the Procrustes distance."""
    P = resample_outline(blob, n)
    z = P[:, 0] + 1j * P[:, 1]
    z = z - z.mean()
    return z / np.linalg.norm(z)


def procrustes_distances(z: np.ndarray, spectra: np.ndarray, mirrored: np.ndarray) -> np.ndarray:
    """The full Procrustes distance 1 - |<z, w>|^2 of a unit outline to unit outlines given by
    their conjugate spectra, at the best start point (FFT correlation), rotation (the
    correlation's phase) and, with the mirrored outlines' spectra, mirror image."""
    F = np.fft.fft(z)
    best = np.maximum(
        np.abs(np.fft.ifft(F[None] * spectra, axis=-1)).max(axis=-1),
        np.abs(np.fft.ifft(F[None] * mirrored, axis=-1)).max(axis=-1),
    )
    return 1.0 - best**2


def _mirror(sig: np.ndarray) -> np.ndarray:
    """The signature of the mirrored outline: the order reversed (an outline is always traced
    the same way round, so a mirrored part's convex corners keep their triangle areas' sign)."""
    return np.ascontiguousarray(sig[..., ::-1])


def template_spectra(templates: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The templates' conjugate spectra, as they are and mirrored, and their squared norms
    (computed once per model)."""
    t = np.asarray(templates, dtype=np.float32)
    return (
        np.ascontiguousarray(np.conj(np.fft.rfft(t, axis=-1))),
        np.ascontiguousarray(np.conj(np.fft.rfft(_mirror(t), axis=-1))),
        np.sum(t.astype(float) ** 2, axis=(1, 2)),
    )


def correlate(queries: np.ndarray, spectra) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, t) each: the least squared distance between query and template signatures under
    every circular shift and the mirror image (FFT cross-correlation), the shift ``s`` that
    gives it (``np.roll(query, -s)`` lies on the template) and whether it is the mirror."""
    q = np.asarray(queries, dtype=np.float32)
    n = q.shape[-1]
    FT, FM, nt = spectra
    FQ = np.fft.rfft(q, axis=-1)
    corr = [np.fft.irfft((FQ[:, None] * F[None]).sum(axis=2), n=n, axis=-1) for F in (FT, FM)]
    best = [c.max(axis=-1) for c in corr]
    mirrored = best[1] > best[0]
    shift = np.where(mirrored, corr[1].argmax(axis=-1), corr[0].argmax(axis=-1))
    nq = np.sum(q.astype(float) ** 2, axis=(1, 2))[:, None]
    return nq + nt[None, :] - 2 * np.maximum(best[0], best[1]), shift, mirrored


def signature_distances(queries: np.ndarray, templates: np.ndarray) -> np.ndarray:
    """(q, t): the correlation distance of :func:`correlate` between signatures."""
    return correlate(queries, template_spectra(templates))[0]


@dataclass
class ImprovedRecognizer:
    """The improved recognizer. The trained instances nearest under the correlation distance
    (every start point, rotation and the mirror; scale removed by the signature) are compared
    again by two distances: dynamic time warping (dtaidistance, a band of ``DTW_WINDOW``
    points) of the signatures aligned by the best shift, which allows for stretches of the
    outline being longer or shorter, and the full Procrustes distance of the outlines
    themselves, which sees their overall form; each over its typical value on the training
    data, the second weighted by ``PROCRUSTES_WEIGHT``. The nearest instance names the object;
    the answer is void unless its distance is at most ``max_distance`` and the nearest instance
    of another object is ``min_ratio`` times farther. The scales and both thresholds are
    calibrated on the training data (:meth:`calibrate`)."""

    names: list[str]
    templates: np.ndarray  # (instances, channels, points): the signatures
    shapes: np.ndarray  # (instances, points) complex: the unit outlines
    max_distance: float = np.inf
    min_ratio: float = 1.0
    calibration: dict[str, float] = field(default_factory=dict)
    scales: tuple[float, float] = (1.0, 1.0)  # typical DTW and Procrustes distances

    def __post_init__(self) -> None:
        self.templates = np.asarray(self.templates, dtype=float)
        self.shapes = np.asarray(self.shapes, dtype=complex)
        if len(self.names) != len(self.templates) or len(self.shapes) != len(self.templates):
            raise ValueError("the model's names, signatures and outlines differ in number")
        self._names = np.asarray(self.names)
        self._spectra = template_spectra(self.templates)
        FT = self._spectra[0]
        w = np.full(FT.shape[-1], 2.0)
        w[0] = 1.0
        if self.templates.shape[-1] % 2 == 0:
            w[-1] = 1.0
        # per template, weighted spectrum magnitudes: the correlation is at most their
        # product with the query's (Cauchy-Schwarz per frequency), a bound on the distance
        self._bound = (np.abs(FT) * w).reshape(len(FT), -1) / self.templates.shape[-1]
        # the templates as DTW takes them: (points, channels), and mirrored
        self._series = np.ascontiguousarray(self.templates.transpose(0, 2, 1))
        self._mirrored = np.ascontiguousarray(_mirror(self.templates).transpose(0, 2, 1))
        self._shape_spectra = np.conj(np.fft.fft(self.shapes, axis=-1))
        self._mirror_spectra = np.conj(np.fft.fft(np.conj(self.shapes)[:, ::-1], axis=-1))

    @classmethod
    def from_blobs(cls, names: list[str], blobs: list[Blob]) -> ImprovedRecognizer:
        return cls(
            list(names),
            np.stack([improved_signature(b) for b in blobs]),
            np.stack([outline_shape(b) for b in blobs]),
        )

    def candidates(
        self, signature: np.ndarray, allowed: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The templates to compare again: the ``CANDIDATES`` nearest by correlation and the
        ``OTHER_CANDIDATES`` nearest of objects other than the nearest's, among the
        ``SCREENED`` with the smallest bound; their indices, shifts and mirror flags."""
        FT, FM, nt = self._spectra
        q = np.asarray(signature, dtype=np.float32)[None]
        mag = np.abs(np.fft.rfft(q, axis=-1)).reshape(-1)
        bound = float(np.sum(q.astype(float) ** 2)) + nt - 2 * (self._bound @ mag)
        if allowed is not None:
            bound = np.where(allowed, bound, np.inf)
        m = min(SCREENED, int(np.sum(np.isfinite(bound))))
        if m == 0:
            raise ValueError("the model has no trained instances to compare with")
        idx = np.argpartition(bound, m - 1)[:m] if m < len(bound) else np.arange(len(bound))
        d, shift, mirrored = correlate(q, (FT[idx], FM[idx], nt[idx]))
        order = np.lexsort((idx, d[0]))  # by distance, ties by index: deterministic
        idx, shift, mirrored = idx[order], shift[0, order], mirrored[0, order]
        names = self._names[idx]
        other = np.flatnonzero(names != names[0])[:OTHER_CANDIDATES]
        keep = np.union1d(np.arange(min(CANDIDATES, len(idx))), other)
        return idx[keep], shift[keep], mirrored[keep]

    def raw_distances(
        self, signature: np.ndarray, shape: np.ndarray, allowed: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The candidates' indices, DTW and Procrustes distances to a query."""
        idx, shift, mirrored = self.candidates(signature, allowed)
        q = np.asarray(signature, dtype=float)
        n = q.shape[-1]
        twice = np.ascontiguousarray(np.concatenate([q, q], axis=-1).T)  # rows: points
        dtw = np.empty(len(idx))
        for k, (i, s, m) in enumerate(zip(idx, shift, mirrored, strict=True)):
            a = twice[int(s) : int(s) + n]  # the query rolled by -s, (points, channels)
            t = self._mirrored[i] if m else self._series[i]
            dtw[k] = dtw_ndim.distance_fast(a, t, window=DTW_WINDOW)
        proc = procrustes_distances(shape, self._shape_spectra[idx], self._mirror_spectra[idx])
        return idx, dtw, proc

    def combine(self, dtw: np.ndarray, proc: np.ndarray) -> np.ndarray:
        return dtw / self.scales[0] + PROCRUSTES_WEIGHT * proc / self.scales[1]

    def distances(
        self, signature: np.ndarray, shape: np.ndarray, allowed: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The candidates' indices and their distances to the query."""
        idx, dtw, proc = self.raw_distances(signature, shape, allowed)
        return idx, self.combine(dtw, proc)

    def decide(self, idx: np.ndarray, d: np.ndarray) -> tuple[str, float, float]:
        """(nearest object, its distance, the ratio of the nearest other object's to it)."""
        k = int(np.argmin(d))
        names = self._names[idx]
        other = d[names != names[k]]
        ratio = float(other.min() / max(d[k], 1e-12)) if len(other) else np.inf
        return str(names[k]), float(d[k]), ratio

    def accepts(self, distance: float, ratio: float) -> bool:
        return distance <= self.max_distance and ratio >= self.min_ratio

    def recognize(self, blob: Blob) -> Recognition:
        d = self.distances(improved_signature(blob), outline_shape(blob))
        nearest, dist, ratio = self.decide(*d)
        name = nearest if self.accepts(dist, ratio) else None
        return Recognition(name, nearest, dist, None, blob.blobs, "improved")

    def loo(self) -> dict[str, np.ndarray]:
        """Every training instance recognized by the others (known: its own object's other
        instances among them) and by the other objects alone (unknown); the distances' scales
        set first, as the median DTW and Procrustes distances to the known cases' candidates."""
        n = len(self.templates)
        raw = []
        for i in range(n):
            known = np.ones(n, bool)
            known[i] = False
            unknown = self._names != self._names[i]
            raw.append(
                [self.raw_distances(self.templates[i], self.shapes[i], a) for a in (known, unknown)]
            )
        self.scales = (
            float(np.median(np.concatenate([r[0][1] for r in raw]))),
            float(np.median(np.concatenate([r[0][2] for r in raw]))),
        )
        out = {k: np.empty(n) for k in ("kd", "kr", "ud", "ur")}
        out["right"] = np.zeros(n, bool)
        for i, (k, u) in enumerate(raw):
            name, out["kd"][i], out["kr"][i] = self.decide(k[0], self.combine(k[1], k[2]))
            out["right"][i] = name == self._names[i]
            _, out["ud"][i], out["ur"][i] = self.decide(u[0], self.combine(u[1], u[2]))
        return out

    def calibrate(self, target_void: float = TARGET_VOID, loo=None) -> dict[str, np.ndarray]:
        """Set the scales and choose (max_distance, min_ratio) on the training instances by
        :func:`calibrate_reject` over :meth:`loo`; returns the leave-one-out results."""
        r = self.loo() if loo is None else loo
        self.max_distance, self.min_ratio, self.calibration = calibrate_reject(r, target_void)
        return r


def calibrate_reject(loo: dict[str, np.ndarray], target_void: float = TARGET_VOID):
    """A reject rule (max distance, min ratio) from leave-one-out results: ``kd``, ``kr`` the
    nearest distance and ratio of each instance among the others, ``right`` whether the
    nearest is its own object, ``ud``, ``ur`` the same with its object left out whole. Among
    the rules that return at least ``target_void`` of the left-out objects void, the one with
    the most instances right; returns (max_distance, min_ratio, its rates)."""
    kd, kr, right, ud, ur = (np.asarray(loo[k]) for k in ("kd", "kr", "right", "ud", "ur"))
    best = (-1.0, np.inf, 1.0, 0.0)
    for rho in np.round(np.arange(1.0, 2.001, 0.025), 3):
        for tau in np.unique(np.quantile(np.r_[ud, kd], np.linspace(0.0, 1.0, 201))):
            void = float(np.mean(~((ud <= tau) & (ur >= rho))))
            acc = float(np.mean(right & (kd <= tau) & (kr >= rho)))
            if void >= target_void and acc > best[0]:
                best = (acc, float(tau), float(rho), void)
    acc, tau, rho, void = best
    return (
        tau,
        rho,
        {
            "leave_one_out_top1": acc,
            "leave_one_object_out_void": void,
            "nearest_neighbour_top1": float(np.mean(right)),
            "target_void": target_void,
        },
    )


def loo_from_matrix(D: np.ndarray, names) -> dict[str, np.ndarray]:
    """:func:`calibrate_reject`'s leave-one-out results from a full distance matrix (for the
    baseline, whose distance is cheap)."""
    names = np.asarray(names)
    D = np.array(D, dtype=float)
    np.fill_diagonal(D, np.inf)
    same = names[:, None] == names[None]

    def nearest(M):
        k = np.argmin(M, axis=1)
        d = M[np.arange(len(M)), k]
        other = np.where(names[None] == names[k][:, None], np.inf, M).min(axis=1)
        return names[k], d, other / np.maximum(d, 1e-12)

    cls, kd, kr = nearest(D)
    _, ud, ur = nearest(np.where(same, np.inf, D))
    return {"kd": kd, "kr": kr, "right": cls == names, "ud": ud, "ur": ur}
