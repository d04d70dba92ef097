"""Distributed weighted least squares (WLS) by Metropolis–Hastings average consensus, and the
local estimate of the swarm centroid.

Implements the report's §III-A (distributed WLS with Metropolis–Hastings weights, beliefs about
different agents uncorrelated, so the matrix C is block diagonal), §IV-B (localization) and
§IV-C (local estimate of the global centroid); original code: ``distribute_positions_WLS.m`` and
``wls_global_centroid.m`` (code notes §2.5, §2.6).

Algorithm
---------
The communication graph of the step has bidirectional links E and degrees d_i. The
Metropolis–Hastings weights are

    W_ij = 1 / (1 + max(d_i, d_j))   for (i, j) in E,
    W_ii = 1 - sum_j W_ij,            W_ij = 0 otherwise,

so W is symmetric, doubly stochastic and non-negative, and W^K tends, on each connected
component C of n_c agents, to the averaging projector (1/n_c on the component's block).

Agent m holds, for every agent j it knows, its belief in information form

    F_0[m, j] = P_mj^-1,   a_0[m, j] = P_mj^-1 x_mj     (zero when m does not know j).

K synchronous rounds F_{k+1}[i] = sum_m W_im F_k[m] (same for a) are one matrix power applied
along the agent axis, F_K = W^K F_0 and a_K = W^K a_0 (never a Python loop over the rounds).
Agent i scales by its own indicator consensus n_hat_i = 1 / (W^K)_ii, which tends to n_c:

    x_ij = F_K[i, j]^-1 a_K[i, j],    P_ij = (n_hat_i F_K[i, j])^-1.

At convergence (``iterations=0``) every agent of component C holds exactly the centralized WLS
of its component, P_Cj = (sum_{m in C} F_0[m, j])^-1 and x_Cj = P_Cj sum_{m in C} a_0[m, j].

Vectorized over agents and components (issue 16): the components come from a minimum-label
propagation over the edge arrays; the limit is computed once per (component, known agent) from
the known blocks only (sorted by component, agent and holder, summed in the holders' order by
one sequential accumulate over the segments, padded with -0.0; without links, where every agent
is its own component, already in that order and one block each) and gathered back to the
agents' rows, and so is the centroid (:func:`wls_consensus_centroid`;
:func:`wls_consensus_centroid_blocks` takes the known blocks themselves, which spares the caller
the dense (N, N, 3, 3) information arrays); K rounds stack the components of the same size, so
that one ``matrix_power`` of a (g, s, s) stack serves g components. No loop over the agents or
the components; the per-component loop it replaced is kept as the reference of the tests
(``tests/controllers/oracle_consensus.py``).

Differences from the original code
----------------------------------
* Covariance scale (code notes §4, bug 2): the original returns P = F_K^-1 without the factor
  n_hat_i, i.e. n_c times the centralized WLS covariance at convergence (the self covariance
  after the WLS can then exceed the KF one). Here the result is scaled so that at convergence it
  is exactly the centralized WLS. The original value is ``n_hat[i] * cov[i, j]``, which is why
  :func:`wls_consensus` returns ``n_hat``.
* Iterations: the original runs 999 rounds; ``iterations=999`` reproduces that, and
  ``iterations=0`` gives the exact limit.
* Unknown agents: the original gives them a 1e8 I covariance (information 1e-8 I); here they
  carry exactly zero information and a ``known`` mask says which blocks are meaningful.

As in the report, the self estimate after the WLS drives avoidance and guidance while the next
KF/EKF step starts from the pre-WLS estimate; that choice belongs to the caller.

Beliefs are swarm-shaped arrays (DESIGN §4): ``[i, j]`` is what agent i believes about agent j.
"""

from __future__ import annotations

import operator
from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = [
    "ConsensusResult",
    "centroid_estimate",
    "consensus_matrix",
    "metropolis_hastings_weights",
    "wls_consensus",
    "wls_consensus_centroid",
    "wls_consensus_centroid_blocks",
]


def _edges(n: int, links: np.ndarray) -> np.ndarray:
    """Validated undirected edges (E, 2), each pair sorted (i < j), without duplicates."""
    arr = np.asarray(links)
    if arr.size == 0:
        return np.empty((0, 2), dtype=np.intp)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"links must have shape (E, 2), not {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"links must hold integer agent indices, not {arr.dtype}")
    if arr.min() < 0 or arr.max() >= n:
        raise ValueError(f"link endpoints must be in [0, {n}), got [{arr.min()}, {arr.max()}]")
    if np.any(arr[:, 0] == arr[:, 1]):
        raise ValueError("links must join two different agents (no self-loops)")
    lo, hi = arr.min(axis=1).astype(np.intp), arr.max(axis=1).astype(np.intp)
    keys = np.unique(lo * n + hi)  # the sorted pairs, sorted as rows (lexicographically)
    return np.column_stack([keys // n, keys % n])


def _n_agents(n: int) -> int:
    n = operator.index(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, not {n}")
    return n


def _iterations(iterations: int) -> int:
    if isinstance(iterations, bool):
        raise TypeError("iterations must be an int, not a bool")
    k = operator.index(iterations)
    if k < 0:
        raise ValueError(f"iterations must be >= 0 (0 = to convergence), not {k}")
    return k


def _mh(n: int, edges: np.ndarray) -> np.ndarray:
    """Metropolis–Hastings matrix (n, n) from validated edges."""
    deg = np.bincount(edges.ravel(), minlength=n)
    w = 1.0 / (1.0 + np.maximum(deg[edges[:, 0]], deg[edges[:, 1]]))
    weights = np.zeros((n, n))
    weights[edges[:, 0], edges[:, 1]] = w
    weights[edges[:, 1], edges[:, 0]] = w
    weights[np.diag_indices(n)] = 1.0 - weights.sum(axis=1)
    return weights


#: rounds of label propagation before the components are left to scipy (a long chain of
#: agents numbered at random needs many rounds; small swarms converge in a few)
_PROPAGATION_ROUNDS = 8


def _labels(n: int, edges: np.ndarray) -> tuple[np.ndarray, int]:
    """Connected component of every agent (n,), numbered 0..C-1 in the order of their smallest
    agent, and C. Minimum-label propagation along the edges with pointer jumping (a label is
    always an agent of the same component, never above the agent's own index) to the fixed
    point where every component carries its smallest agent: a few vectorized rounds, without
    the cost of building a sparse matrix; scipy's connected_components where it has not
    converged after :data:`_PROPAGATION_ROUNDS` rounds."""
    label = np.arange(n)
    if not len(edges):  # every agent its own component, numbered as itself
        return label, n
    a, b = edges[:, 0], edges[:, 1]
    for _ in range(_PROPAGATION_ROUNDS if len(edges) else 0):
        lowest = np.minimum(label[a], label[b])
        new = label.copy()
        np.minimum.at(new, a, lowest)
        np.minimum.at(new, b, lowest)
        new = new[new]  # pointer jumping
        if np.array_equal(new, label):
            break
        label = new
    else:
        if len(edges):
            graph = coo_matrix((np.ones(len(edges)), (a, b)), shape=(n, n))
            n_comp, comp = connected_components(graph, directed=False)
            smallest = np.full(n_comp, n)
            np.minimum.at(smallest, comp, np.arange(n))
            label = smallest[comp]
    roots, labels = np.unique(label, return_inverse=True)
    return labels.astype(np.intp), len(roots)


#: the last graph's components: (n, shape, dtype, bytes of the links) -> (labels, n_comp); the
#: graph of a swarm changes only now and then, so that most steps find it here
_LAST_COMPONENTS: dict[tuple, tuple[np.ndarray, int]] = {}


def _components(n: int, links: np.ndarray) -> tuple[np.ndarray, int]:
    """:func:`_labels` of the validated links, the last graph's remembered (labels read-only)."""
    arr = np.asarray(links)
    key = (n, arr.shape, arr.dtype.str, arr.tobytes())
    hit = _LAST_COMPONENTS.get(key)
    if hit is not None:
        return hit
    labels, n_comp = _labels(n, _edges(n, arr))
    labels.setflags(write=False)
    _LAST_COMPONENTS.clear()
    _LAST_COMPONENTS[key] = labels, n_comp
    return labels, n_comp


def _size_groups(labels: np.ndarray, n_comp: int) -> list[np.ndarray]:
    """The components grouped by size: per distinct size s, the (g, s) array of the agents
    (ascending) of its g components, so that a stack of (s, s) blocks serves all g at once."""
    order = np.argsort(labels, kind="stable")
    sizes = np.bincount(labels, minlength=n_comp)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    groups = []
    for s in np.unique(sizes):  # a few distinct sizes, not one pass per component
        first = starts[sizes == s]
        groups.append(order[first[:, None] + np.arange(s)[None, :]])
    return groups


def _block_powers(weights: np.ndarray, members: np.ndarray, k: int) -> np.ndarray:
    """(g, s, s) the K-th powers of the weight blocks of g components of s agents."""
    block = weights[members[:, :, None], members[:, None, :]]
    return np.linalg.matrix_power(block, k)


def metropolis_hastings_weights(n: int, links: np.ndarray) -> np.ndarray:
    """Metropolis–Hastings consensus weights of an undirected graph.

    W_ij = 1 / (1 + max(d_i, d_j)) for a link (i, j), W_ii = 1 - sum_j W_ij, 0 otherwise,
    where d_i is the number of distinct neighbours of i.

    Parameters
    ----------
    n : int
        Number of agents N.
    links : (E, 2) int array
        Undirected links as agent index pairs, i != j. Order within a pair and duplicates do not
        matter. An empty array means no links.

    Returns
    -------
    (N, N) float array
        Symmetric, doubly stochastic, non-negative weight matrix (dimensionless).

    Raises
    ------
    ValueError
        On a malformed link array, a self-loop or an index outside [0, N).
    """
    n = _n_agents(n)
    return _mh(n, _edges(n, links))


def consensus_matrix(n: int, links: np.ndarray, iterations: int) -> np.ndarray:
    """Transition matrix of K synchronous consensus rounds, W^K.

    Parameters
    ----------
    n : int
        Number of agents N.
    links : (E, 2) int array
        Undirected links, as in :func:`metropolis_hastings_weights`.
    iterations : int
        Number of rounds K >= 1, computed by repeated squaring (``np.linalg.matrix_power``) on
        each connected component. ``0`` means "to convergence": the exact limit of W^K, the
        per-component averaging projector (1/n_c on the block of a component of n_c agents).

    Returns
    -------
    (N, N) float array
        W^K, or the projector for ``iterations=0``; block diagonal over the components.
    """
    n = _n_agents(n)
    k = _iterations(iterations)
    edges = _edges(n, links)
    labels, n_comp = _labels(n, edges)
    if k == 0:
        sizes = np.bincount(labels, minlength=n_comp)
        same = labels[:, None] == labels[None, :]
        return np.where(same, 1.0 / sizes[labels][:, None], 0.0)
    weights = _mh(n, edges)
    out = np.zeros((n, n))
    for members in _size_groups(labels, n_comp):
        out[members[:, :, None], members[:, None, :]] = _block_powers(weights, members, k)
    return out


def _symmetric(p: np.ndarray) -> np.ndarray:
    return 0.5 * (p + p.swapaxes(-1, -2))


def wls_consensus(
    info: np.ndarray,
    info_vec: np.ndarray,
    known: np.ndarray,
    links: np.ndarray,
    iterations: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Distributed WLS of the agents' positions, in information form (report §III-A).

    F_K[i, j] = sum_m (W^K)_im F_0[m, j] and a_K[i, j] = sum_m (W^K)_im a_0[m, j]; then
    x_ij = F_K[i, j]^-1 a_K[i, j] and P_ij = (n_hat_i F_K[i, j])^-1 with
    n_hat_i = 1 / (W^K)_ii. At convergence every agent of a connected component C holds the
    centralized WLS of C: P_Cj = (sum_{m in C} F_0[m, j])^-1, x_Cj = P_Cj sum_{m in C} a_0[m, j].
    Agent i's output depends only on the data of the agents within K links of i.

    Parameters
    ----------
    info : (N, N, 3, 3) float array, 1/m^2
        ``info[i, j]`` is agent i's information matrix (inverse covariance) about agent j's
        position before the consensus. Blocks where ``known`` is False are ignored (they may
        hold anything, NaN included) and count as zero information.
    info_vec : (N, N, 3) float array, 1/m
        ``info_vec[i, j] = info[i, j] @ mean_ij``; ignored where ``known`` is False.
    known : (N, N) bool array
        ``known[i, j]``: agent i has a belief about agent j before the consensus.
    links : (E, 2) int array
        Bidirectional links of this step, as in :func:`metropolis_hastings_weights`.
    iterations : int
        Number of consensus rounds K >= 1, or 0 for "to convergence" (the exact limit).

    Returns
    -------
    mean : (N, N, 3) float array, m
        ``mean[i, j]``: agent i's fused estimate of agent j's position.
    cov : (N, N, 3, 3) float array, m^2
        ``cov[i, j]``: its covariance, symmetrized.
    known_after : (N, N) bool array
        True where some agent m with (W^K)_im > 0 knew j. Where False, ``mean`` and ``cov`` are
        placeholder zeros (never NaN) that must not be used.
    n_hat : (N,) float array
        Each agent's estimate of the size of its component, 1 / (W^K)_ii (exactly n_c for
        ``iterations=0``). The original code's covariance is ``n_hat[i] * cov[i, j]``.
    """
    info = np.asarray(info, dtype=float)
    info_vec = np.asarray(info_vec, dtype=float)
    known = np.asarray(known, dtype=bool)
    n = known.shape[0]
    assert known.shape == (n, n), known.shape
    assert info.shape == (n, n, 3, 3), info.shape
    assert info_vec.shape == (n, n, 3), info_vec.shape
    k = _iterations(iterations)
    edges = _edges(n, links)
    labels, n_comp = _labels(n, edges)
    if k == 0:
        limit = _limit(info, info_vec, known, labels, n_comp)
        mean, cov, comp_known = limit.dense(n_comp, n)
        return mean[labels], cov[labels], comp_known[labels], limit.n_hat(labels, n_comp)
    return _rounds(info, info_vec, known, labels, n_comp, _mh(n, edges), k)


class _Limit(NamedTuple):
    """The centralized WLS of every component (the consensus limit), held sparsely: one
    entry per (component c, agent j known in c), sorted by c then j."""

    comp: np.ndarray  # (G,) component c
    agent: np.ndarray  # (G,) agent j
    mean: np.ndarray  # (G, 3) x_Cj, m
    cov: np.ndarray  # (G, 3, 3) P_Cj, m², symmetrized

    def dense(self, n_comp: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(C, N, 3), (C, N, 3, 3), (C, N): every component's row of beliefs."""
        mean = np.zeros((n_comp, n, 3))
        cov = np.zeros((n_comp, n, 3, 3))
        known = np.zeros((n_comp, n), dtype=bool)
        mean[self.comp, self.agent] = self.mean
        cov[self.comp, self.agent] = self.cov
        known[self.comp, self.agent] = True
        return mean, cov, known

    @staticmethod
    def n_hat(labels: np.ndarray, n_comp: int) -> np.ndarray:
        return np.bincount(labels, minlength=n_comp)[labels].astype(float)


def _limit(info: np.ndarray, info_vec: np.ndarray, known: np.ndarray, labels: np.ndarray,
           n_comp: int) -> _Limit:  # fmt: skip
    """P_Cj = (sum_{m in C} F_0[m, j])^-1, x_Cj = P_Cj sum_{m in C} a_0[m, j] for every
    component C and agent j known in C, from the known blocks only (:func:`_limit_blocks`)."""
    m, j = np.nonzero(known)
    return _limit_blocks(info[m, j], info_vec[m, j], m, j, labels, n_comp)


def _limit_blocks(info: np.ndarray, info_vec: np.ndarray, m: np.ndarray, j: np.ndarray,
                  labels: np.ndarray, n_comp: int) -> _Limit:  # fmt: skip
    """:func:`_limit` from the known blocks ``info[p] = F_0[m[p], j[p]]`` (and ``info_vec``),
    (m, j) in row-major order (np.nonzero's): the blocks are sorted by (C, j, m) and summed per
    (C, j) in the order of m (the order of a sum over the agents). Without links (every agent
    its own component) the blocks are already in that order, each (C, j) one block."""
    if m.size == 0:
        empty = np.zeros(0, dtype=np.intp)
        return _Limit(empty, empty, np.zeros((0, 3)), np.zeros((0, 3, 3)))
    if n_comp == len(labels):  # no links: labels are the agents, one block per (C, j)
        p = np.linalg.inv(info)
        x = np.einsum("jab,jb->ja", p, info_vec)
        return _Limit(m, j, x, _symmetric(p))
    c = labels[m]
    s = np.lexsort((m, j, c))
    m, j, c = m[s], j[s], c[s]
    first = np.ones(len(c), dtype=bool)
    first[1:] = (c[1:] != c[:-1]) | (j[1:] != j[:-1])
    starts = np.flatnonzero(first)
    counts = np.diff(np.append(starts, len(c)))
    p = np.linalg.inv(_segment_sums(info[s], starts, counts))  # (G, 3, 3)
    x = np.einsum("jab,jb->ja", p, _segment_sums(info_vec[s], starts, counts))
    return _Limit(c[starts], j[starts], x, _symmetric(p))


def _segment_sums(values: np.ndarray, starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(G, ...) the sums of the G segments ``values[starts[g] : starts[g] + counts[g]]``
    (contiguous, in order, covering values), each added in order (the rounding of a sum over
    the agents one after the other). The segments are padded with -0.0 (x + (-0.0) = x for
    every x, signed zeros included) to the longest and summed by one sequential
    ``np.add.accumulate``, where the pad stays small (at most 4 times the values); otherwise
    one pass per rank within the segments (at most the number of agents that know one agent),
    not per segment."""
    longest = int(counts.max(initial=1))
    if longest == 1:
        return values[starts].copy()
    if len(starts) * longest <= 4 * len(values) + 4096:
        seg = np.repeat(np.arange(len(starts)), counts)
        pad = np.full((len(starts), longest) + values.shape[1:], -0.0)
        pad[seg, np.arange(len(values)) - starts[seg]] = values
        return np.add.accumulate(pad, axis=1)[:, -1]
    out = values[starts].copy()
    for rank in range(1, longest):
        longer = np.flatnonzero(counts > rank)
        out[longer] += values[starts[longer] + rank]
    return out


def _rounds(info: np.ndarray, info_vec: np.ndarray, known: np.ndarray, labels: np.ndarray,
            n_comp: int, weights: np.ndarray, k: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """K rounds: F_K = W^K F_0 and a_K = W^K a_0 on the components, stacked by size."""
    n = known.shape[0]
    mean = np.zeros((n, n, 3))
    cov = np.zeros((n, n, 3, 3))
    known_after = np.zeros((n, n), dtype=bool)
    n_hat = np.empty(n)
    for members in _size_groups(labels, n_comp):
        g, s = members.shape
        wk = _block_powers(weights, members, k)  # (g, s, s)
        n_hat[members] = 1.0 / np.diagonal(wk, axis1=1, axis2=2)
        # the agents known by some agent of these components
        cols = np.flatnonzero(known[members].any(axis=(0, 1)))
        if cols.size == 0:
            continue
        at = (members[:, :, None], cols[None, None, :])
        kn = known[at]  # (g, s, k_c)
        f0 = np.where(kn[..., None, None], info[at], 0.0)  # (g, s, k_c, 3, 3)
        a0 = np.where(kn[..., None], info_vec[at], 0.0)  # (g, s, k_c, 3)
        f = (wk @ f0.reshape(g, s, -1)).reshape(f0.shape)
        a = (wk @ a0.reshape(g, s, -1)).reshape(a0.shape)
        reach = (wk > 0) @ kn  # boolean matmul: some m with (W^K)_im > 0 knows j
        q, r, c = np.nonzero(reach)
        f_inv = np.linalg.inv(f[q, r, c])
        rows, colsj = members[q, r], cols[c]
        mean[rows, colsj] = np.einsum("pab,pb->pa", f_inv, a[q, r, c])
        cov[rows, colsj] = _symmetric(f_inv / n_hat[rows, None, None])
        known_after[rows, colsj] = True
    return mean, cov, known_after, n_hat


class ConsensusResult(NamedTuple):
    """The output of :func:`wls_consensus_centroid` (shapes and units of
    :func:`wls_consensus` and :func:`centroid_estimate`)."""

    mean: np.ndarray  # (N, N, 3) m
    cov: np.ndarray  # (N, N, 3, 3) m²
    known: np.ndarray  # (N, N) bool
    n_hat: np.ndarray  # (N,)
    centroid: np.ndarray  # (N, 3) m
    centroid_cov: np.ndarray  # (N, 3, 3) m²


def wls_consensus_centroid(
    info: np.ndarray,
    info_vec: np.ndarray,
    known: np.ndarray,
    links: np.ndarray,
    iterations: int,
) -> ConsensusResult:
    """:func:`wls_consensus` followed by :func:`centroid_estimate` of its output (every agent
    must know itself). At convergence (``iterations=0``) the agents of a component hold the
    same beliefs, so the centroid is computed once per component (the same arithmetic)."""
    known = np.asarray(known, dtype=bool)
    n = known.shape[0]
    if not known.diagonal().all():
        raise ValueError(f"every agent must know itself; agents {np.flatnonzero(~np.diag(known))}")
    if _iterations(iterations) > 0 or n == 0:
        mean, cov, known_after, n_hat = wls_consensus(info, info_vec, known, links, iterations)
        return ConsensusResult(mean, cov, known_after, n_hat,
                               *centroid_estimate(mean, cov, known_after))  # fmt: skip
    info = np.asarray(info, dtype=float)
    info_vec = np.asarray(info_vec, dtype=float)
    assert known.shape == (n, n), known.shape
    assert info.shape == (n, n, 3, 3), info.shape
    assert info_vec.shape == (n, n, 3), info_vec.shape
    m, j = np.nonzero(known)
    return _limit_centroid(info[m, j], info_vec[m, j], m, j, links, n)


def wls_consensus_centroid_blocks(info: np.ndarray, info_vec: np.ndarray, known: np.ndarray,
                                  links: np.ndarray, iterations: int) -> ConsensusResult:
    """:func:`wls_consensus_centroid` from the known blocks only: ``info`` (M, 3, 3) and
    ``info_vec`` (M, 3) are the blocks of :func:`wls_consensus_centroid`'s arguments at
    ``np.nonzero(known)`` (in that order), which spares the caller the dense (N, N, 3, 3)
    arrays; the result is the same, to the bit."""
    known = np.asarray(known, dtype=bool)
    n = known.shape[0]
    if not known.diagonal().all():
        raise ValueError(f"every agent must know itself; agents {np.flatnonzero(~np.diag(known))}")
    m, j = np.nonzero(known)
    assert info.shape == (len(m), 3, 3) and info_vec.shape == (len(m), 3), (info.shape, len(m))
    if _iterations(iterations) > 0 or n == 0:
        dense_info = np.zeros((n, n, 3, 3))
        dense_vec = np.zeros((n, n, 3))
        dense_info[m, j] = info
        dense_vec[m, j] = info_vec
        return wls_consensus_centroid(dense_info, dense_vec, known, links, iterations)
    return _limit_centroid(np.asarray(info, float), np.asarray(info_vec, float), m, j, links, n)


def _limit_centroid(info: np.ndarray, info_vec: np.ndarray, m: np.ndarray, j: np.ndarray,
                    links: np.ndarray, n: int) -> ConsensusResult:  # fmt: skip
    """The consensus limit and its centroids from the known blocks (at (m, j), row-major)."""
    labels, n_comp = _components(n, links)
    limit = _limit_blocks(info, info_vec, m, j, labels, n_comp)
    mean, cov, comp_known = limit.dense(n_comp, n)
    centroid, centroid_cov = _centroid_rows(limit.comp, limit.mean, limit.cov, n_comp)
    if n_comp == n:  # no links: the component rows are the agents' rows, each of one agent
        return ConsensusResult(mean, cov, comp_known, np.ones(n), centroid, centroid_cov)
    n_hat = limit.n_hat(labels, n_comp)
    return ConsensusResult(mean[labels], cov[labels], comp_known[labels], n_hat,
                           centroid[labels], centroid_cov[labels])  # fmt: skip


def _centroid_rows(rows: np.ndarray, mean: np.ndarray, cov: np.ndarray, n_rows: int
                   ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The inverse-covariance-weighted mean of the blocks of every row: ``rows`` (M,) sorted,
    every row 0..n_rows-1 present; a row of one block takes that block."""
    if len(rows) == n_rows:  # every row one block: its own
        return mean.copy(), cov.copy()
    info = np.linalg.inv(cov)  # (M, 3, 3)
    vec = np.einsum("pab,pb->pa", info, mean)
    starts = np.searchsorted(rows, np.arange(n_rows))
    c_cov = _symmetric(np.linalg.inv(np.add.reduceat(info, starts, axis=0)))
    cen = np.einsum("iab,ib->ia", c_cov, np.add.reduceat(vec, starts, axis=0))
    alone = np.bincount(rows, minlength=n_rows) == 1
    cen[alone] = mean[starts[alone]]
    c_cov[alone] = cov[starts[alone]]
    return cen, c_cov


def centroid_estimate(
    mean: np.ndarray, cov: np.ndarray, known: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each agent's local estimate of the swarm centroid (report §IV-C).

    c_i = (sum_j P_ij^-1)^-1 sum_j P_ij^-1 x_ij over the agents j that i knows (itself
    included): the inverse-covariance-weighted mean of agent i's beliefs. An agent that knows
    only itself takes its own position (exactly ``mean[i, i]``, ``cov[i, i]``).

    Parameters
    ----------
    mean : (N, N, 3) float array, m
        ``mean[i, j]``: agent i's estimate of agent j's position (e.g. after :func:`wls_consensus`).
    cov : (N, N, 3, 3) float array, m^2
        Covariances of those estimates; ignored where ``known`` is False.
    known : (N, N) bool array
        Blocks to use. Every agent must know itself (``known[i, i]``).

    Returns
    -------
    c : (N, 3) float array, m
        Estimated centroid for each agent.
    c_cov : (N, 3, 3) float array, m^2
        (sum_j P_ij^-1)^-1, the covariance of c_i if i's beliefs are independent (the
        uncertainty of the weighted mean, not the spread of the swarm).

    Raises
    ------
    ValueError
        If some agent does not know itself.
    """
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    known = np.asarray(known, dtype=bool)
    n = known.shape[0]
    assert known.shape == (n, n), known.shape
    assert mean.shape == (n, n, 3), mean.shape
    assert cov.shape == (n, n, 3, 3), cov.shape
    if not known.diagonal().all():
        raise ValueError(f"every agent must know itself; agents {np.flatnonzero(~np.diag(known))}")
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 3, 3))
    r, c = np.nonzero(known)  # row-major, so each row's blocks are contiguous
    return _centroid_rows(r, mean[r, c], cov[r, c], n)
