"""Bayesian localization of registry frames against a node map (ColonMapper's discrete filter).

State: a probability per node. Prediction spreads mass to nodes within `radius` hops of the chain
(symmetric, no forward bias: withdrawal runs backwards). Likelihood: the top-K nodes by similarity get
their (rescaled) similarity or a floor, the rest a constant. A frame is localized at the centre of the
7-node window holding the most mass (its most probable node), if that mass exceeds the gate; otherwise it is 'N' and the filter
keeps running."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LocalizationParams:
    alpha: float = 0.95             # mass kept within the neighbourhood by the prediction
    radius: int = 2                 # hops of the neighbourhood (including the node itself)
    # ColonMapper's 7 suits its nodes; with calibrated forced checks (4 frames apart on app.synth) nodes
    # are shorter, 7 of them reach past the place and the filter drifted to look-alike places. Withdrawal
    # precision/recall at 10 mm, K = 4 / 3 / 2 / 1: 0.89/0.83, 0.92/0.87, 0.95/0.88, 0.94/0.85 (app.synth
    # seed 7, 1500 frames; seed 13 and a 400-frame procedure alike)
    top_k: int = 2
    tau_l: float = 0.5              # rescaled similarity below which a top-K node gets l_weak
    l_weak: float = 0.3
    l_other: float = 0.2            # likelihood of nodes outside the top-K
    window: int = 7                 # nodes in the gate window (i-3..i+3)
    start_prior: float = 0.9        # prior mass on the known start node (node 0: the scope enters there)
    query_step: int = 1             # localize every n-th registry frame
    use_rejects: bool = True        # 'diffusion' strategy: frames that look like rejected views are N
    # ... unless that reject lies within this many nodes of the chain of where the filter is: a reject between two nodes is a stretch the map nearly covers, and diffusing there
    # cost most of the recall. Diffusion is meant for places the map lacks. -1: always diffuse.
    reject_hops: int = 0
    # A diffused frame still moves the filter: it is evidence, of this likelihood against l_other, for
    # the two nodes on either side of its reject. Without it a diffused frame left the filter where it
    # was, so when the withdrawal dwelt on a place that had become a reject while the filter sat two
    # nodes off, every frame of the dwell diffused and none was localized (app.synth fast seed 7, with
    # the ORB corner fallback: 110 frames of one 145-frame pause). 0: ColonMapper's rule (no update).
    l_reject: float = 0.3
    sim_lo: float = 0.0             # similarity rescaling to [0.2, 1]: lo -> 0.2, hi -> 1 (recalibrated)
    sim_hi: float = 1.0
    # Sequence matching (SeqSLAM-style) of the likelihood input: the similarity of query q to view v is
    # the mean over d in -seq_half..seq_half of sim(q + d, v + slope*d), best over seq_slopes. Negative
    # slopes follow a withdrawal backwards through the entry map, positive ones a re-pass; 0 a pause.
    # 0 turns it off (single-frame similarity, as ColonMapper).
    seq_half: int = 5
    seq_slopes: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    # Registry frames between the sequence's taps (d runs over -seq_half..seq_half times this), set per
    # run by calibration from how fast the frames decorrelate. 11 taps one frame apart span ~10 mm of
    # colon at app.synth's fast speed but ~2 mm at the realistic 0.2 mm per frame, where they add
    # little beyond one frame; spacing the same 11 taps keeps the span in appearance change (and the
    # cost) the same at any camera speed.
    seq_step: int = 1


# queries whose likelihood rows the filter builds at a time (each row is its own query's)
LIKE_BLOCK = 1024


@dataclass
class Localization:
    query: np.ndarray               # (Q,) registry indices queried
    node: np.ndarray                # (Q,) node id (map numbering) or -1 when not localized
    mass: np.ndarray                # (Q,) posterior mass of the best 7-node window
    best: np.ndarray                # (Q,) node id at the best window even when below the gate
    gate: float


def transition_matrix(n: int, alpha: float, radius: int) -> np.ndarray:
    """T[j, i] = P(node i | node j): alpha spread evenly over Nb(j), 1 - alpha over the rest."""
    idx = np.arange(n)
    near = np.abs(idx[:, None] - idx[None, :]) <= radius
    nb = near.sum(axis=1, keepdims=True).astype(np.float64)
    far = np.maximum(n - nb, 1.0)
    t = np.where(near, alpha / nb, (1 - alpha) / far)
    t[nb[:, 0] == n] = 1.0 / n      # tiny maps: everything is a neighbour
    return t


def rescale(sim: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return 0.2 + 0.8 * np.clip((sim - lo) / max(hi - lo, 1e-6), 0.0, 1.0)


def node_similarity(queries: np.ndarray, views: np.ndarray, owner: np.ndarray, n_nodes: int,
                    batch: int = 2048) -> np.ndarray:
    """(Q, N) max cosine similarity of each query to each node's views."""
    out = np.full((queries.shape[0], n_nodes), -1.0, np.float32)
    order = np.argsort(owner, kind="stable")
    owner_sorted = owner[order]
    starts = np.searchsorted(owner_sorted, np.arange(n_nodes))
    for s in range(0, queries.shape[0], batch):
        sims = queries[s:s + batch] @ views[order].T
        present = np.bincount(owner_sorted, minlength=n_nodes) > 0
        red = np.maximum.reduceat(sims, starts[present], axis=1) if present.any() else sims[:, :0]
        out[s:s + batch, present] = red
    return out


def sequence_similarity(descriptors: np.ndarray, query: np.ndarray, view_rows: np.ndarray, half: int,
                        slopes: tuple[float, ...], block: int = 1024, step: int = 1) -> np.ndarray:
    """(Q, V) similarity of the query sequence around each q to the frame sequence through each view.

    Frames around a view need not belong to its node: they are the stretch of colon the view was taken
    in, and their descriptors are stored anyway. Errors of single frames (a fold seen from another
    angle, a blurred frame) are mostly independent along a sequence; the place is not."""
    return sequence_similarities(descriptors, query, [np.asarray(view_rows, np.int64)], half, slopes, block,
                                 step)[0]


def sequence_similarities(descriptors: np.ndarray, query: np.ndarray, view_sets: list[np.ndarray], half: int,
                          slopes: tuple[float, ...], block: int = 1024, step: int = 1) -> list[np.ndarray]:
    """sequence_similarity for several view sets (the variants' maps and rejects) in one pass.

    The query-to-frame products are the cost (seconds on a 45,000-frame procedure), and the sets share
    most of their frames, so each block of queries is multiplied once with the union of their columns.
    Slopes and offsets map onto few column shifts (step * round(slope * k), k in -half..half), so each set
    gathers one matrix per shift and the slopes add row slices of those."""
    outs = [np.empty((query.size, len(r)), np.float32) for r in view_sets]
    for s0, parts in sequence_blocks(descriptors, query, view_sets, half, slopes, block, step):
        for out, part in zip(outs, parts, strict=True):
            out[s0:s0 + part.shape[0]] = part
    return outs


def sequence_blocks(descriptors: np.ndarray, query: np.ndarray, view_sets: list[np.ndarray], half: int,
                    slopes: tuple[float, ...], block: int = 1024, step: int = 1, columns: int = 1024
                    ) -> Iterator[tuple[int, list[np.ndarray]]]:
    """sequence_similarities one block of queries at a time: (first query position, per set its
    (block, V) scores). A caller that reduces each block (to nodes, to the best rejects) never holds
    the (Q, V) matrices: on a 45,000-frame procedure those were ~0.8 GB for the variants' sets together,
    most of Layer 1's peak. A set's views are gathered `columns` at a time; every view's score is
    elementwise in its own column, so the values are those of gathering them all at once."""
    size = descriptors.shape[0]
    step = max(1, int(step))
    taps = np.arange(-half, half + 1)
    offsets = taps * step
    # a slope's view offsets are rounded on the tap grid (multiples of step), so every slope draws on
    # the same 2 * half + 1 column shifts as with step 1 and the cost does not grow with the step
    shifts = {s: [int(round(s * k)) * step for k in taps] for s in slopes}
    distinct = sorted({e for per in shifts.values() for e in per})
    all_rows = np.concatenate([np.asarray(r, np.int64) for r in view_sets]) if view_sets else np.zeros(0, np.int64)
    cols = np.unique(np.clip(all_rows[:, None] + np.asarray(distinct)[None, :], 0, size - 1))
    if query.size == 0 or cols.size == 0:
        return
    pos = np.full(size, -1, np.int64)
    pos[cols] = np.arange(cols.size)
    col_desc = descriptors[cols]
    gathers = [{e: pos[np.clip(np.asarray(r, np.int64) + e, 0, size - 1)] for e in distinct} for r in view_sets]
    contiguous = query.size < 2 or bool(np.all(np.diff(query) == 1))
    columns = max(1, int(columns))
    for s0 in range(0, query.size, block):
        qb = query[s0:s0 + block]
        lo = max(0, int(qb.min()) + int(offsets[0]))
        hi = min(size, int(qb.max()) + int(offsets[-1]) + 1)
        sims = descriptors[lo:hi] @ col_desc.T
        row_sel = []
        for d in offsets:
            rows = np.clip(qb + d, 0, size - 1) - lo
            row_sel.append(slice(rows[0], rows[-1] + 1) if contiguous and rows[0] + rows.size - 1 == rows[-1]
                           else rows)
        parts = []
        for gather, rows_of_set in zip(gathers, view_sets, strict=True):
            part = np.empty((qb.size, len(rows_of_set)), np.float32)
            for c0 in range(0, part.shape[1], columns):
                shifted = {e: np.take(sims, ci[c0:c0 + columns], axis=1) for e, ci in gather.items()}
                width = min(columns, part.shape[1] - c0)
                best = None
                for per_slope in shifts.values():
                    acc = np.zeros((qb.size, width), np.float32)
                    for sel, e in zip(row_sel, per_slope, strict=True):
                        acc += shifted[e][sel]
                    best = acc if best is None else np.maximum(best, acc)
                part[:, c0:c0 + width] = best / offsets.size
            parts.append(part)
        del sims
        yield s0, parts


@dataclass(frozen=True)
class MapSpec:
    """What a localization runs against: view descriptors, their node position (owner) and registry
    rows, and the rejects' descriptors and rows (None: no rejects)."""
    views: np.ndarray
    owner: np.ndarray
    n_nodes: int
    view_rows: np.ndarray | None = None
    reject_views: np.ndarray | None = None
    reject_rows: np.ndarray | None = None


def likelihood_inputs(descriptors: np.ndarray, query: np.ndarray, specs: list[MapSpec],
                      params: LocalizationParams) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per spec: the (Q, N) query-to-node similarity and, per query, -1 or (when it looks more like the
    rejects than like the nodes: 'diffusion') the chain position of its best reject: the number of
    nodes whose first view precedes it, so the reject lies between positions p - 1 and p.

    With sequence matching, every spec's sequence scores come from one shared pass, and each block of
    queries is reduced to nodes (and to its best rejects) as it comes: every step after the per-view
    scores works row by row, so no (Q, V) matrix is kept."""
    seq = params.seq_half > 0
    wanted: list[np.ndarray] = []
    slots: list[tuple[int | None, int | None]] = []     # per spec: its views' and its rejects' set
    for spec in specs:
        v = r = None
        if seq and spec.view_rows is not None:
            v = len(wanted)
            wanted.append(np.asarray(spec.view_rows, np.int64))
            if spec.reject_rows is not None and _has_rejects(spec, params):
                r = len(wanted)
                wanted.append(np.asarray(spec.reject_rows, np.int64))
        slots.append((v, r))
    out = []
    reducers = []
    for spec, (v, r) in zip(specs, slots, strict=True):
        n_nodes, owner = spec.n_nodes, spec.owner
        sims = (np.full((query.size, n_nodes), -1.0, np.float32) if v is not None
                else node_similarity(descriptors[query], spec.views, owner, n_nodes))
        reject_at = np.full(query.size, -1, np.int64)
        gap = None
        rejects = _has_rejects(spec, params)
        if rejects and spec.reject_rows is not None and spec.view_rows is not None:
            firsts = np.full(n_nodes, np.iinfo(np.int64).max, np.int64)
            np.minimum.at(firsts, owner, np.asarray(spec.view_rows, np.int64))
            r_rows = np.asarray(spec.reject_rows, np.int64)
            gap = np.searchsorted(np.sort(firsts), r_rows)
            # A reject past either end of the chain lies between no two nodes; beside the end node
            # only while within one sequence window of it (2 * seq_half * seq_step frames). Farther
            # out the map lacks that stretch: app.synth seed 205 at realistic speed had rejects
            # for 35 mm of cecum past the last node, and the withdrawal there was localized at it.
            rows_v = np.asarray(spec.view_rows, np.int64)
            reach = 2 * max(params.seq_half, 1) * max(params.seq_step, 1)
            past = ((gap >= n_nodes) & (r_rows - rows_v[owner == n_nodes - 1].max() > reach)) | (
                (gap <= 0) & (rows_v[owner == 0].min() - r_rows > reach))
            gap[past] = np.iinfo(np.int32).max
        # per-frame reject scores where the sequence pass does not give them
        rsim_all = descriptors[query] @ spec.reject_views.T if rejects and r is None else None
        out.append((sims, reject_at))
        reducers.append((spec, v, r, sims, reject_at, gap, rsim_all, rejects))

    def reduce(s0: int, parts: list[np.ndarray] | None, seq_only: bool) -> None:
        for spec, v, r, sims, reject_at, gap, rsim_all, rejects in reducers:
            if (v is not None) != seq_only:
                continue
            n_nodes, owner = spec.n_nodes, spec.owner
            s1 = s0 + (parts[v].shape[0] if parts is not None and v is not None else sims.shape[0] - s0)
            sb = sims[s0:s1]
            if v is not None:
                per_view = parts[v]
                if np.all(np.diff(owner) >= 0):
                    present = np.bincount(owner, minlength=n_nodes) > 0
                    starts = np.searchsorted(owner, np.flatnonzero(present))
                    sb[:, present] = np.maximum.reduceat(per_view, starts, axis=1)
                else:
                    for k in range(n_nodes):
                        sb[:, k] = per_view[:, owner == k].max(axis=1)
            if not rejects:
                continue
            r3 = min(3, spec.reject_views.shape[0])
            # the same sequence scores as the nodes get: a per-frame score would lose to them by design
            rsim = parts[r] if r is not None else rsim_all[s0:s1]
            rs = np.sort(rsim, axis=1)[:, -r3:].mean(axis=1)
            m3 = np.sort(sb, axis=1)[:, -min(3, n_nodes):].mean(axis=1)
            diffuse = rs > m3
            at = reject_at[s0:s1]
            if gap is not None:
                at[diffuse] = gap[np.argmax(rsim[diffuse], axis=1)]
            else:
                at[diffuse] = np.iinfo(np.int32).max      # no chain position known: never near

    if wanted:
        for s0, parts in sequence_blocks(descriptors, query, wanted, params.seq_half, tuple(params.seq_slopes),
                                         step=params.seq_step):
            reduce(s0, parts, True)
    if query.size:
        reduce(0, None, False)
    return out


def _has_rejects(spec: MapSpec, params: LocalizationParams) -> bool:
    return params.use_rejects and spec.reject_views is not None and spec.reject_views.shape[0] > 0


def query_rows(descriptors: np.ndarray, params: LocalizationParams) -> np.ndarray:
    return np.arange(0, descriptors.shape[0], params.query_step, dtype=np.int64)


def localize(descriptors: np.ndarray, views: np.ndarray, owner: np.ndarray, n_nodes: int,
             params: LocalizationParams, gate: float, reject_views: np.ndarray | None = None,
             node_ids: np.ndarray | None = None, view_rows: np.ndarray | None = None,
             reject_rows: np.ndarray | None = None,
             inputs: tuple[np.ndarray, np.ndarray] | None = None,
             query: np.ndarray | None = None) -> Localization:
    """Run the filter over registry frames 0, step, 2*step, ... against nodes 0..n_nodes-1 (positions).

    views/owner: stacked view descriptors and the node position of each; node_ids maps positions to
    the map's node ids in the output; view_rows (registry index of each view) enables sequence
    matching when params.seq_half > 0. inputs: this map's likelihood_inputs when the caller computed
    them already (the variants share one pass). query: the registry rows to run the filter over, in
    order (default every query_step-th row; another procedure's rows stacked after the map's own:
    app/pipeline/topology/cross.py)."""
    query = query_rows(descriptors, params) if query is None else np.asarray(query, np.int64)
    ids = np.arange(n_nodes) if node_ids is None else np.asarray(node_ids)
    q_count = query.size
    if n_nodes == 0 or q_count == 0:
        empty = np.full(q_count, -1, np.int64)
        return Localization(query, empty, np.zeros(q_count, np.float32), empty.copy(), gate)
    if inputs is None:
        spec = MapSpec(views, owner, n_nodes, view_rows, reject_views, reject_rows)
        inputs = likelihood_inputs(descriptors, query, [spec], params)[0]
    sims, reject_at = inputs
    k = min(params.top_k, n_nodes)
    like_block = max(1, int(LIKE_BLOCK))

    def likelihoods(s0: int) -> np.ndarray:
        """The likelihood rows of queries s0.. (a block of them: each row is its own query's, so
        the filter never needs the whole (Q, N) float64 matrix, 0.1 GB or more on a long procedure)."""
        part = sims[s0:s0 + like_block]
        top = np.argpartition(-part, k - 1, axis=1)[:, :k]
        like = np.full(part.shape, params.l_other, np.float64)
        top_s = rescale(np.take_along_axis(part, top, axis=1), params.sim_lo, params.sim_hi)
        np.put_along_axis(like, top, np.where(top_s >= params.tau_l, top_s, params.l_weak), axis=1)
        return like

    trans = transition_matrix(n_nodes, params.alpha, params.radius)
    p = np.full(n_nodes, 1.0 / n_nodes)
    p[0] = params.start_prior         # then renormalised, as ColonMapper does
    p /= p.sum()
    half = params.window // 2
    kernel = np.ones(2 * half + 1)
    node = np.full(q_count, -1, np.int64)
    best = np.zeros(q_count, np.int64)
    mass = np.zeros(q_count, np.float32)
    like = likelihoods(0)
    for q in range(q_count):
        if q % like_block == 0 and q:
            like = likelihoods(q)
        # where the filter is: the last posterior's mode (the prediction spreads a peak evenly over its
        # neighbourhood, so its own argmax is the neighbourhood's first node)
        at = int(np.argmax(p))
        p = p @ trans
        diffuse = False
        if reject_at[q] >= 0:
            g = int(reject_at[q])
            diffuse = params.reject_hops < 0 or (g - 1 - at if at < g else at - g) > params.reject_hops
        if not diffuse:
            p = p * like[q % like_block]
        elif params.l_reject > 0 and reject_at[q] <= n_nodes:
            g = int(reject_at[q])
            toward = np.full(n_nodes, params.l_other)
            toward[max(g - 1, 0):min(g + 1, n_nodes)] = params.l_reject
            p = p * toward
        total = p.sum()
        p = p / total if total > 0 else np.full(n_nodes, 1.0 / n_nodes)
        a = np.convolve(p, kernel, mode="same")
        w = int(np.argmax(a))
        # the node reported is the most probable one inside the best window: on maps of <= 7 nodes
        # every window holds all the mass and the window centre alone would say nothing
        lo_, hi_ = max(0, w - half), min(n_nodes, w + half + 1)
        b = lo_ + int(np.argmax(p[lo_:hi_]))
        best[q], mass[q] = ids[b], a[w]
        if a[w] > gate and not diffuse:
            node[q] = ids[b]
    return Localization(query, node, mass, best, gate)
