"""Which columns of a stored descriptor mean the same in every procedure.

Localizing one procedure's frames against another's map (app/pipeline/topology/cross.py) reads only
the descriptors Layer 1 stored for each (decoding either video again would cost more than the whole
link may). The classical descriptor's VLAD block is projected through a codebook and a PCA learnt on
its own procedure, so two procedures' VLAD columns are not comparable; its lumen-centred ring
spectrum (the last 3 x rings x freqs columns, z-scored over its own procedure, which absorbs the
other examination's light and preparation) is the same function of the frame in both. A learned
descriptor with fixed weights is comparable as a whole."""

from __future__ import annotations

from typing import Any

FIXED_WEIGHT_ENGINES = ("netvlad",)


def shared_columns(info: dict[str, Any], dims: int) -> slice | None:
    """The columns comparable across procedures described by `info` (a topology document's
    `descriptor`), or None where the engine has none."""
    name = info.get("name")
    if name in FIXED_WEIGHT_ENGINES:
        return slice(0, dims)
    if name != "classical":
        return None
    params = info.get("params") or {}
    weight = params.get("polar_weight", 0.0)
    if weight is None:       # learnt on the procedure (version 3 on): the share it used
        weight = (info.get("learnt") or {}).get("polar_weight", 0.0)
    if float(weight) <= 0:
        return None
    ring = 3 * int(params["polar_rings"]) * int(params["polar_freqs"])
    return slice(dims - ring, dims) if 0 < ring < dims else None


def same_engine(info_a: dict[str, Any], info_b: dict[str, Any]) -> bool:
    """Both procedures described by one engine, version and parameters (else no column means the same)."""
    return all(info_a.get(k) == info_b.get(k) for k in ("name", "version", "params"))
