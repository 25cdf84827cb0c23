"""Mating and variation operators over whole populations (arrays, never individuals).

The formulas are pymoo 0.6.2's: ``cross_sbx`` (Deb's bounded SBX) and ``mut_pm`` (polynomial
mutation), applied elementwise in the same floating-point order, so the same uniform numbers
give the same bits. Every random number comes from the ``numpy.random.Generator`` passed in,
drawn in the order each docstring states, so a seed reproduces a run bit for bit.

Draw primitives (documented once, used everywhere):

- a *coin* with probability p comes from the raw 64-bit outputs of ``rng.bit_generator``
  (``random_raw``), read little-endian: a fair coin (p == 0.5) is one bit (64 per output,
  least significant first); any other p is one 32-bit word ``w`` (two per output, low half
  first), true when ``w < round(p * 2**32)``, so p is exact to 2**-33. p <= 0 and p >= 1
  draw nothing. This is 2 (32-bit) to 7 (1-bit) times cheaper than ``rng.random() < p``.
- a *uniform* is ``rng.random()`` (53 bits, as pymoo draws it).
- a *sparse mask* (polynomial mutation) is ``K = rng.binomial(n, p)`` and then
  ``rng.choice(n, K, replace=False, shuffle=False)``, sorted; this is exactly n independent
  coins in distribution and costs O(K) instead of O(n).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "binary_tournament",
    "block_sbx",
    "pair_mask",
    "polynomial_mutation",
    "sbx",
    "segmented_mask",
]

_TWO32 = 1 << 32
#: pymoo's ``cross_sbx`` threshold: variables closer than this are not crossed.
SBX_EPS = 1.0e-14


# ---------------------------------------------------------------------------------------------
# Draw primitives
# ---------------------------------------------------------------------------------------------


def _coins(rng: np.random.Generator, n: int, p: float) -> np.ndarray:
    """n independent Bernoulli(p) draws from the raw bit stream (see the module docstring)."""
    if p <= 0.0:
        return np.zeros(n, dtype=bool)
    if p >= 1.0:
        return np.ones(n, dtype=bool)
    if p == 0.5:
        raw = rng.bit_generator.random_raw((n + 63) // 64)
        octets = raw.astype("<u8", copy=False).view(np.uint8)
        return np.unpackbits(octets, count=n, bitorder="little").view(bool)
    threshold = round(p * _TWO32)
    raw = rng.bit_generator.random_raw((n + 1) // 2)
    if threshold >= _TWO32:
        return np.ones(n, dtype=bool)
    return raw.astype("<u8", copy=False).view("<u4")[:n] < np.uint32(threshold)


def _sparse_positions(rng: np.random.Generator, n: int, p: float) -> np.ndarray:
    """Sorted flat positions of n independent Bernoulli(p) trials that came up true."""
    if p <= 0.0 or n == 0:
        return np.empty(0, dtype=np.intp)
    if p >= 1.0:
        return np.arange(n, dtype=np.intp)
    k = int(rng.binomial(n, p))
    pos = rng.choice(n, size=k, replace=False, shuffle=False).astype(np.intp, copy=False)
    pos.sort()
    return pos


def _bounds(
    xl: np.ndarray | float, xu: np.ndarray | float, n_var: int
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds as two contiguous float64 (n_var,) arrays (scalars broadcast)."""
    out = []
    for b in (xl, xu):
        a = np.asarray(b, dtype=np.float64)
        if a.shape != (n_var,):
            a = np.ascontiguousarray(np.broadcast_to(a, (n_var,)))
        out.append(a)
    return out[0], out[1]


# ---------------------------------------------------------------------------------------------
# Selection
# ---------------------------------------------------------------------------------------------


def binary_tournament(CV: np.ndarray, n_select: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n_select`` binary-tournament winners (pymoo ``comp_by_cv_then_random``).

    Candidates are consecutive entries of ``ceil(2 n_select / N)`` random permutations of the
    population (pymoo's TournamentSelection). If either candidate is infeasible (CV > 0) the
    smaller CV wins; on a CV tie, or when both are feasible, a fair coin decides.
    Draws: the permutations (``rng.permutation(N)`` each), then ``n_select`` coins.
    """
    CV = np.asarray(CV, dtype=np.float64).reshape(-1)
    n = CV.shape[0]
    if n_select < 0:
        raise ValueError("n_select must be >= 0")
    if n_select == 0:
        return np.empty(0, dtype=np.intp)
    if n == 0:
        raise ValueError("cannot select from an empty population")
    n_random = 2 * n_select
    n_perms = -(-n_random // n)
    perms = np.concatenate([rng.permutation(n) for _ in range(n_perms)])
    pairs = perms[:n_random].reshape(n_select, 2)
    a, b = pairs[:, 0], pairs[:, 1]
    ca, cb = CV[a], CV[b]
    coin = _coins(rng, n_select, 0.5)
    decided = ((ca > 0.0) | (cb > 0.0)) & (ca != cb)
    pick_b = (decided & (cb < ca)) | (~decided & coin)
    return np.where(pick_b, b, a).astype(np.intp, copy=False)


# ---------------------------------------------------------------------------------------------
# Crossover masks
# ---------------------------------------------------------------------------------------------


def pair_mask(n_pairs: int, n_var: int, prob: float, rng: np.random.Generator) -> np.ndarray:
    """(n_pairs, n_var) bool: a whole pair is open to crossover with probability ``prob``.

    Draws: ``n_pairs`` coins (none when prob is 0 or 1, as in plain NSGA-III).
    """
    crossed = _coins(rng, n_pairs, prob)
    return np.repeat(crossed[:, None], n_var, axis=1)


def segmented_mask(
    blocks: np.ndarray,
    threat1: np.ndarray,
    threat2: np.ndarray,
    pc1: float,
    pc2: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """(n_pairs, n_var) bool: DSNSGA-III's segmented crossover decision.

    ``blocks`` (n_var,) gives each variable's block (its UAV, ids 0..B-1 with B = max + 1);
    ``threat1``/``threat2`` (n_pairs, n_var) mark each parent's threat-area variables. A
    pair's threat segment of block b is the union of both parents' threat variables in b; the
    rest of b is its non-threat segment. For every pair and block, one coin (pc1) opens the
    whole threat segment and another (pc2) the whole non-threat segment.
    Draws: n_pairs * B coins for pc1 (pair-major), then n_pairs * B coins for pc2.
    """
    blocks = np.asarray(blocks, dtype=np.intp).reshape(-1)
    t1 = np.asarray(threat1, dtype=bool)
    t2 = np.asarray(threat2, dtype=bool)
    if t1.shape != t2.shape or t1.ndim != 2 or t1.shape[1] != blocks.shape[0]:
        raise ValueError(
            f"threat masks must both be (n_pairs, {blocks.shape[0]}); got {t1.shape}, {t2.shape}"
        )
    n_pairs = t1.shape[0]
    if blocks.shape[0] == 0:
        return np.zeros(t1.shape, dtype=bool)
    if blocks.min() < 0:
        raise ValueError("block ids must be >= 0")
    n_blocks = int(blocks.max()) + 1
    open_threat = _coins(rng, n_pairs * n_blocks, pc1).reshape(n_pairs, n_blocks)
    open_other = _coins(rng, n_pairs * n_blocks, pc2).reshape(n_pairs, n_blocks)
    threat = t1 | t2
    # logical blend rather than np.where, which is several times slower on bool arrays
    return (open_threat[:, blocks] & threat) | (open_other[:, blocks] & ~threat)


# ---------------------------------------------------------------------------------------------
# SBX
# ---------------------------------------------------------------------------------------------


def _sbx_betaq(beta: np.ndarray, u: np.ndarray, eta: float) -> np.ndarray:
    """pymoo's ``calc_betaq`` (overwrites ``beta``): the spread factor for the shared uniform u.

    Both branches go through one ``np.power`` on a selected base: the same bits as pymoo,
    which evaluates each branch separately (boolean indexing is several times slower).
    """
    alpha = np.subtract(2.0, np.power(beta, -(eta + 1.0), out=beta), out=beta)
    low = u <= np.divide(1.0, alpha)
    ua = u * alpha
    other = np.divide(1.0, np.subtract(2.0, ua, out=alpha), out=alpha)
    base = np.where(low, ua, other)
    return np.power(base, (1.0 / (eta + 1.0)), out=base)


def _sbx_values(
    p1: np.ndarray,
    p2: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    eta: float,
    u: np.ndarray,
    swap: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Children of the crossed variables (1-D, all aligned), formulas as pymoo ``cross_sbx``.

    ``u`` is the uniform shared by both children, ``swap`` the exchange coin. The lower child
    goes to child 1 unless ``swap`` (the net effect of pymoo's xor with the parents' order).
    In-place steps keep pymoo's operation order, hence its exact bits.
    """
    y1 = np.minimum(p1, p2)
    y2 = np.maximum(p1, p2)
    delta = y2 - y1
    total = y1 + y2
    # beta = 1.0 + (2.0 * (y1 - xl) / delta); c1 = 0.5 * ((y1 + y2) - betaq * delta)
    beta = np.subtract(y1, lo, out=y1)
    beta *= 2.0
    beta /= delta
    beta += 1.0
    c1 = _sbx_betaq(beta, u, eta)
    c1 *= delta
    np.subtract(total, c1, out=c1)
    c1 *= 0.5
    # beta = 1.0 + (2.0 * (xu - y2) / delta); c2 = 0.5 * ((y1 + y2) + betaq * delta)
    beta = np.subtract(hi, y2, out=y2)
    beta *= 2.0
    beta /= delta
    beta += 1.0
    c2 = _sbx_betaq(beta, u, eta)
    c2 *= delta
    c2 += total
    c2 *= 0.5
    for c in (c1, c2):
        np.maximum(c, lo, out=c)
        np.minimum(c, hi, out=c)
    return np.where(swap, c2, c1), np.where(swap, c1, c2)


def sbx(
    P1: np.ndarray,
    P2: np.ndarray,
    xl: np.ndarray | float,
    xu: np.ndarray | float,
    eta: float,
    rng: np.random.Generator,
    prob_var: float = 0.5,
    active: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Deb's bounded SBX on pairs (P1[i], P2[i]) -> new arrays (C1, C2), as pymoo ``cross_sbx``.

    A variable is crossed when its coin (``prob_var``) comes up, it is in ``active`` (optional
    (n_pairs, n_var) bool; this is how pair- and block-level probabilities are applied),
    |x1 - x2| > 1e-14 and xl < xu. Every other variable is copied unchanged; crossed values
    are clipped to the bounds (parents are assumed within them).
    Draws: n_pairs * n_var coins (row-major; none if prob_var is 0 or 1), then one uniform per
    crossed variable (row-major), then one exchange coin (0.5) per crossed variable.
    """
    P1 = np.ascontiguousarray(P1, dtype=np.float64)
    P2 = np.ascontiguousarray(P2, dtype=np.float64)
    if P1.ndim != 2 or P1.shape != P2.shape:
        raise ValueError(
            f"parents must be two equal (n_pairs, n_var) arrays: {P1.shape}, {P2.shape}"
        )
    n_pairs, n_var = P1.shape
    lo, hi = _bounds(xl, xu, n_var)
    eta = float(eta)

    cross = _coins(rng, n_pairs * n_var, prob_var).reshape(n_pairs, n_var)
    if active is not None:
        active = np.asarray(active, dtype=bool)
        if active.shape != (n_pairs, n_var):
            raise ValueError(f"active must be ({n_pairs}, {n_var}); got {active.shape}")
        cross &= active
    cross &= np.abs(P1 - P2) > SBX_EPS
    fixed = lo == hi
    if fixed.any():
        cross[:, fixed] = False

    idx = np.flatnonzero(cross)
    u = rng.random(idx.shape[0])
    swap = _coins(rng, idx.shape[0], 0.5)

    col = np.tile(np.arange(n_var, dtype=np.intp), n_pairs).take(idx)  # faster than idx % n_var
    f1 = P1.reshape(-1)
    f2 = P2.reshape(-1)
    v1, v2 = _sbx_values(f1.take(idx), f2.take(idx), lo.take(col), hi.take(col), eta, u, swap)
    C1 = P1.copy()
    C2 = P2.copy()
    C1.reshape(-1)[idx] = v1
    C2.reshape(-1)[idx] = v2
    return C1, C2


def block_sbx(
    P1: np.ndarray,
    P2: np.ndarray,
    xl: np.ndarray | float,
    xu: np.ndarray | float,
    eta: float,
    rng: np.random.Generator,
    active: np.ndarray,
    segment: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """SBX applied to whole segments: DSNSGA-III's "SBX on each segment, as one block".

    ``segment`` (n_pairs, n_var) int gives each variable's segment id within its pair (ids
    0..S-1); ``active`` marks the opened segments. Each opened segment draws one uniform u
    and one spread factor beta_q (Deb's SBX, unbounded form); its children are
    c1 = ((1 + beta_q) x1 + (1 - beta_q) x2) / 2 and c2 = ((1 - beta_q) x1 + (1 + beta_q) x2)
    / 2, clipped to the bounds. Every child segment is one blend of its parents' segments, on
    its own parent's side, so two smooth parent paths give two smooth children.
    Draws: n_pairs * S uniforms (pair-major), nothing else.
    """
    P1 = np.ascontiguousarray(P1, dtype=np.float64)
    P2 = np.ascontiguousarray(P2, dtype=np.float64)
    n_pairs, n_var = P1.shape
    lo, hi = _bounds(xl, xu, n_var)
    segment = np.asarray(segment, dtype=np.intp)
    n_seg = int(segment.max()) + 1 if segment.size else 0
    u = rng.random((n_pairs, n_seg))
    e = 1.0 / (float(eta) + 1.0)
    beta = np.where(u <= 0.5, 2.0 * u, 0.5 / (1.0 - u)) ** e  # (n_pairs, n_seg)
    b = np.take_along_axis(beta, segment, axis=1)
    mean = 0.5 * (P1 + P2)
    half = 0.5 * b * (P1 - P2)
    active = np.asarray(active, dtype=bool)  # variables outside it are copied exactly
    C1 = np.where(active, np.clip(mean + half, lo, hi), P1)
    C2 = np.where(active, np.clip(mean - half, lo, hi), P2)
    return C1, C2


# ---------------------------------------------------------------------------------------------
# Polynomial mutation
# ---------------------------------------------------------------------------------------------


def _pm_values(
    x: np.ndarray, lo: np.ndarray, hi: np.ndarray, eta: float, u: np.ndarray
) -> np.ndarray:
    """Mutated values of the chosen variables (1-D, aligned), formulas as pymoo ``mut_pm``."""
    span = hi - lo
    delta1 = (x - lo) / span
    delta2 = (hi - x) / span
    mut_pow = 1.0 / (eta + 1.0)
    low = u <= 0.5
    xy = np.where(low, 1.0 - delta1, 1.0 - delta2)
    xyp = np.power(xy, (eta + 1.0))
    val = np.where(
        low,
        2.0 * u + (1.0 - 2.0 * u) * xyp,
        2.0 * (1.0 - u) + 2.0 * (u - 0.5) * xyp,
    )
    pw = np.power(val, mut_pow)
    deltaq = np.where(low, pw - 1.0, 1.0 - pw)
    y = x + deltaq * span
    return np.minimum(np.maximum(y, lo), hi)


def polynomial_mutation(
    X: np.ndarray,
    xl: np.ndarray | float,
    xu: np.ndarray | float,
    eta: float,
    prob: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Polynomial mutation (pymoo ``mut_pm``) of each variable with probability ``prob``.

    Returns a new float64 array; variables with xl == xu are never mutated, mutated values
    are clipped to the bounds. (pymoo's NSGA3 also gates each individual with probability
    0.9, an effective 0.9 / n_var per variable; here the probability is per variable only.)
    Draws: a sparse mask over the N * n_var variables (row-major; module docstring), then one
    uniform per mutated variable of a non-fixed bound, in row-major order.
    """
    X = np.array(X, dtype=np.float64, order="C", copy=True)
    if X.ndim != 2:
        raise ValueError(f"X must be (N, n_var); got {X.shape}")
    n, n_var = X.shape
    lo, hi = _bounds(xl, xu, n_var)
    pos = _sparse_positions(rng, n * n_var, float(prob))
    col = pos % n_var
    free = lo[col] != hi[col]
    if not free.all():
        pos, col = pos[free], col[free]
    u = rng.random(pos.shape[0])
    flat = X.reshape(-1)
    flat[pos] = _pm_values(flat[pos], lo[col], hi[col], float(eta), u)
    return X
