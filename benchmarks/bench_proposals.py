"""The sightings search measured: from one prompt on a lesion's first appearance, does a proposal land
on each of its other appearances?

    python benchmarks/bench_proposals.py synth DIR [DIR ...] --work WORK [--oracle]   # app.synth procedures
    python benchmarks/bench_proposals.py real [--root ~/.cache/lesionmap/cvc-dev]     # real sets, lesions seen twice

synth: each DIR is a `lesionmap synth` procedure (realistic speed). Its VOC boxes give one seed per
appearance (seed_prompts); only the first appearance of each lesion is prompted. `lesionmap analyze`'s
stages run on it (WORK/<name>/run), then the search for every track, timed per lesion. Scored against
the manifest's observations (ground truth enters here only, after the search):
  - appearance recall: the share of the other appearances (those the prompted track does not itself
    reach with IoU >= 0.3) with a proposal inside them at IoU >= 0.3 to the lesion's box in its frame;
  - top-5 precision: correct proposals among each lesion's top five (a proposal is correct when it
    lands so on any appearance of the track's lesion);
  - with --oracle: the correct top-5 proposals are accepted as prompts, the pipeline runs again
    (WORK/<name>/oracle) and Layer 4's same-lesion recall and purity at the adopted threshold 0.5 are
    taken from `lesionmap evaluate`, beside the same figures of the first-appearance-only run;
  - search seconds per lesion, and as a share of the procedure's decode-only time (every frame decoded
    to RGB at source size, app.pipeline.video.iter_frames, timed in this process before the search).

long: the search's cost for one lesion on a 45,000-frame 1240x1080 procedure read from a frame pack
(see long_procedure), beside an estimated decode-only time of that procedure.

real: no CVC-ClinicDB / KUMC development sequence shows a lesion leave the view and come back; the
first 30 % of each sequence stands for the first sighting, the frames from 60 % on for the second
(see `real`)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from app.core.config import Settings  # noqa: E402
from app.engines.tracker.nanotrack_scan import LookScanner  # noqa: E402
from app.media.frame_source import frames_from  # noqa: E402
from app.pipeline.assemble import FrameBox, registry_nodes  # noqa: E402
from app.pipeline.proposals import ProposalParams, search_track  # noqa: E402
from app.pipeline.tracking.prompts import load_voc_dir, seed_prompts  # noqa: E402
from app.pipeline.video import iter_frames  # noqa: E402
from app.stages.proposals import _covered, _target  # noqa: E402
from app.stores.base import StoredTrack  # noqa: E402
from app.synth.truth import load_truth  # noqa: E402
from app.values import box_iou  # noqa: E402

TOP = 5
IOU = 0.3


def first_prompts(truth) -> tuple[list[dict], dict[int, str]]:
    """One prompt per lesion, on its first appearance; and the lesion of each prompt frame (for scoring)."""
    w, h = truth.size
    seeds = seed_prompts(load_voc_dir(truth.voc_dir, width=w, height=h, frame_count=truth.frame_count), width=w, height=h)
    first = {}
    for p in sorted(seeds, key=lambda p: p.frame):
        first.setdefault(p.unique_id, p)
    return ([{"frame": p.frame, "box": list(p.box)} for p in first.values()],
            {p.frame: uid for uid, p in first.items()})


def analyze(video: Path, out: Path, prompts: list[dict]) -> None:
    from app.stages.in_process import analyze as run

    out.mkdir(parents=True, exist_ok=True)
    (out.parent / f"{out.name}.prompts.json").write_text(json.dumps(prompts))
    run(video, out, Settings(), lambda *a: None, lambda *a: None, prompts=out.parent / f"{out.name}.prompts.json")


def stored_tracks(run: Path) -> list[tuple[StoredTrack, int]]:
    doc = json.loads((run / "tracks.json").read_text())
    return [(StoredTrack(t["id"], t["representative"], tuple(t["source_size"]),
                         [FrameBox(f["frame"], tuple(f["box"]), f["outside"], None) for f in t["frames"]]),
             t["prompt"]["frame"]) for t in doc["tracks"] if t["first"] is not None]


def gt_box(truth, frame: int, uid: str):
    return next((b for u, b in truth.boxes(frame) if u == uid), None)


def hits_appearance(truth, uid: str, obs: dict, frame: int, box) -> bool:
    if not obs["first"] <= frame <= obs["last"]:
        return False
    g = gt_box(truth, frame, uid)
    return g is not None and box_iou(tuple(box), g) >= IOU


def decode_only_s(video: Path) -> float:
    t0 = time.perf_counter()
    for _ in iter_frames(video):
        pass
    return time.perf_counter() - t0


def search_all(truth, run: Path, params: ProposalParams) -> tuple[dict[int, list], dict[int, float], list]:
    topology = json.loads((run / "topology.json").read_text())
    ingest = json.loads((run / "ingest.json").read_text())
    stride = ingest["stride"]
    nodes = registry_nodes(topology)
    tracks = stored_tracks(run)
    covered = _covered([t for t, _ in tracks])
    scanner = LookScanner()
    found, seconds = {}, {}
    with frames_from(truth.video_path, None, stride) as frames:
        for track, _ in tracks:
            t0 = time.perf_counter()
            target = _target(frames, track, nodes, stride)
            found[track.id] = [] if target is None else search_track(
                target, frames, scanner, nodes, stride, -(-truth.frame_count // stride), params, covered)
            seconds[track.id] = time.perf_counter() - t0
    return found, seconds, tracks


def score_procedure(truth, tracks, found, uid_of_prompt: dict[int, str]) -> dict:
    observations = {les["unique_id"]: les["observations"] for les in truth.manifest["lesions"]}
    rows = []
    for track, prompt_frame in tracks:
        uid = uid_of_prompt.get(prompt_frame)
        if uid is None or len(observations[uid]) < 2:
            continue
        own = [(f.frame, f.box) for f in track.frames if not f.outside]
        others = [o for o in observations[uid] if not o["first"] <= prompt_frame <= o["last"]]
        reached = [o for o in others if any(hits_appearance(truth, uid, o, f, b) for f, b in own)]
        todo = [o for o in others if o not in reached]
        top = found[track.id][:TOP]
        correct = [p for p in top if any(hits_appearance(truth, uid, o, p.frame, p.box) for o in observations[uid])]
        got = [o for o in todo if any(hits_appearance(truth, uid, o, p.frame, p.box) for p in top)]
        rows.append({"lesion": uid, "track": track.id, "appearances": len(observations[uid]), "others": len(others),
                     "reached_by_track": len(reached), "to_find": len(todo), "found": len(got),
                     "proposals": len(top), "correct": len(correct),
                     "accept": [{"frame": p.frame, "box": list(p.box)} for p in correct],
                     # each proposal: its score, whether it is correct, and which appearance to find it lands on
                     "scored": [[round(p.score, 4), p in correct,
                                 next((i for i, o in enumerate(todo) if hits_appearance(truth, uid, o, p.frame, p.box)), None)]
                                for p in top]})
    return {"lesions": rows}


def layer4(run: Path, truth_dir: Path) -> dict:
    from app.cli import main

    out = run.parent / f"{run.name}.eval"
    main(["evaluate", str(run), "--gt", str(truth_dir), "--out", str(out), "--depth", "none"])
    ev = json.loads((out / "evaluation.json").read_text())["sections"]["identity"]
    row = next(r for r in ev["table"] if abs(r["threshold"] - 0.5) < 1e-9)
    return {"tracks": ev["tracks"], "same_pairs": ev["same_pairs"], "merged": row["merged"], "purity": row["purity"],
            "recall": row["recall"], "cluster_recall": row["cluster_recall"]}


def long_procedure(synth: Path, run: Path, work: Path, frames: int, size: tuple[int, int], stride: int) -> dict:
    """The search's cost on a procedure of `frames` video frames at `size`, the way the server reads it:
    registry frames (every `stride`-th) from a frame pack. The pack holds the synthetic procedure's
    frames upscaled to `size` as JPEGs (the pack's quality), its index cycling through them, so every
    registry frame is one read and one decode at full size; Layer 1's nodes are the run's, tiled over
    the length (the track's place recurs in every tile: the place budget is always full). The track is
    the run's first, its frames and boxes scaled onto the long procedure's grid and size."""
    import struct

    import cv2

    from app.media.frame_pack import DATA, DONE, INDEX
    from app.media.jpeg import JPEG_QUALITY

    truth = load_truth(synth)
    w0, h0 = truth.size
    sx, sy = size[0] / w0, size[1] / h0
    pack = work / f"pack-{frames}-{size[0]}x{size[1]}"
    if not (pack / DONE).is_file():
        pack.mkdir(parents=True, exist_ok=True)
        offsets, blob = [], bytearray()
        for _, rgb in iter_frames(truth.video_path):
            big = cv2.resize(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), size, interpolation=cv2.INTER_LINEAR)
            jpeg = cv2.imencode(".jpg", big, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])[1].tobytes()
            offsets.append((len(blob), len(jpeg)))
            blob += jpeg
        (pack / DATA).write_bytes(bytes(blob))
        entry = struct.Struct("<qqq")
        (pack / INDEX).write_bytes(b"".join(entry.pack(r * stride, *offsets[r % len(offsets)])
                                            for r in range(-(-frames // stride))))
        (pack / DONE).write_text("synthetic long pack\n")
    registry = -(-frames // stride)
    base = registry_nodes(json.loads((run / "topology.json").read_text()))
    nodes = np.resize(base, registry)
    track, _ = stored_tracks(run)[0]
    cycle = len(base)
    scaled = StoredTrack(track.id, None if track.representative is None else track.representative * stride,
                         size, [FrameBox(f.frame * stride, (f.box[0] * sx, f.box[1] * sy, f.box[2] * sx, f.box[3] * sy),
                                         f.outside, None) for f in track.frames if f.frame < cycle])
    t0 = time.perf_counter()
    with frames_from(truth.video_path, pack, stride) as read:
        target = _target(read, scaled, nodes, stride)
        scanned = []
        found = search_track(target, read, LookScanner(), nodes, stride, registry, ProposalParams(),
                             _covered([scaled]), progress=lambda done, total: scanned.append(done))
    search_s = time.perf_counter() - t0
    # decode-only reference: the same frames at `size` through libx264 and back, per frame, times `frames`
    clip = work / f"clip-{size[0]}x{size[1]}.mp4"
    if not clip.is_file():
        from tests.utils.videos import encode

        encode(clip, (cv2.resize(rgb, size) for i, rgb in iter_frames(truth.video_path) if i < 300))
    t0 = time.perf_counter()
    n = sum(1 for _ in iter_frames(clip))
    per_frame = (time.perf_counter() - t0) / n
    return {"frames": frames, "size": list(size), "stride": stride, "search_s": round(search_s, 2),
            "frames_scanned": len(scanned), "proposals": len(found),
            "decode_only_s_estimated": round(per_frame * frames, 1), "decode_ms_per_frame": round(1000 * per_frame, 2),
            "share_of_decode_only": round(search_s / (per_frame * frames), 4)}


def real_sequences(cvc: Path, kumc: Path) -> list[tuple[str, list[Path], list[tuple]]]:
    """(name, frame images, the lesion's box per frame or None) of each development sequence."""
    out = []
    if (cvc / "manifest.json").is_file():
        for seq in json.loads((cvc / "manifest.json").read_text())["sequences"]:
            out.append((seq["name"], [cvc / f["image"] for f in seq["frames"]],
                        [tuple(f["boxes"][0]) if f["boxes"] else None for f in seq["frames"]]))
    if (kumc / "manifest.json").is_file():
        m = json.loads((kumc / "manifest.json").read_text())
        for lesion in m["lesions"]:
            out.append((f"kumc-{lesion}", [kumc / f["image"] for f in m["frames"]],
                        [tuple(f["boxes"][lesion]) if f["boxes"].get(lesion) else None for f in m["frames"]]))
    return out


def real(cvc: Path, kumc: Path, first_share: float, second_from: float) -> dict:
    """No development sequence shows a polyp leave the view and come back, so the two sightings are
    made: the first `first_share` of a sequence's frames is the first sighting (its ground-truth boxes
    stand for the physician's box and a perfect track), the frames from `second_from` on the second.
    A sighting counts as found when a top-5 proposal lands on it (IoU >= 0.3 to its box there)."""
    import cv2

    rows = []
    scanner = LookScanner()
    for name, images, boxes in real_sequences(cvc, kumc):
        n = len(images)
        cut, start = max(1, int(n * first_share)), int(n * second_from)
        track = StoredTrack(1, None, (0, 0), [FrameBox(i, boxes[i], False, None) for i in range(cut) if boxes[i]])

        def read(wanted, images=images):
            for i in sorted(set(wanted)):
                if 0 <= i < len(images):
                    yield i, cv2.cvtColor(cv2.imread(str(images[i])), cv2.COLOR_BGR2RGB)

        params = ProposalParams(exclude_gap=max(0, start - cut - 1))
        t0 = time.perf_counter()
        target = _target(read, track, None, 1)
        found = search_track(target, read, scanner, None, 1, n, params)[:TOP]
        seconds = time.perf_counter() - t0
        lands = [p for p in found if p.frame >= start and boxes[p.frame] and box_iou(p.box, boxes[p.frame]) >= IOU]
        rows.append({"sequence": name, "frames": n, "first": [0, cut - 1], "second": [start, n - 1],
                     "proposals": len(found), "correct": len(lands), "found": bool(lands),
                     "top1": bool(found) and found[0] in lands, "search_s": round(seconds, 2)})
        print(rows[-1], flush=True)
    done = sum(r["found"] for r in rows)
    return {"rows": rows, "sequences": len(rows), "found": done, "top1": sum(r["top1"] for r in rows),
            "precision": round(sum(r["correct"] for r in rows) / max(1, sum(r["proposals"] for r in rows)), 3)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="mode", required=True)
    s = sub.add_parser("synth")
    s.add_argument("dirs", nargs="+", type=Path)
    s.add_argument("--work", type=Path, required=True)
    s.add_argument("--oracle", action="store_true")
    s.add_argument("--params", default="{}", help="JSON of ProposalParams fields")
    s.add_argument("--json", type=Path)
    lp = sub.add_parser("long")
    lp.add_argument("synth", type=Path)
    lp.add_argument("--run", type=Path, required=True, help="a run directory of that procedure (tracks, topology)")
    lp.add_argument("--work", type=Path, required=True)
    lp.add_argument("--frames", type=int, default=45_000)
    lp.add_argument("--size", default="1240x1080")
    lp.add_argument("--stride", type=int, default=2)
    rp = sub.add_parser("real")
    rp.add_argument("--cvc", type=Path, default=Path.home() / ".cache" / "lesionmap" / "cvc-dev")
    rp.add_argument("--kumc", type=Path, default=Path.home() / ".cache" / "lesionmap" / "kumc-dev")
    rp.add_argument("--first-share", type=float, default=0.3)
    rp.add_argument("--second-from", type=float, default=0.6)
    args = ap.parse_args(argv)
    if args.mode == "real":
        result = real(args.cvc, args.kumc, args.first_share, args.second_from)
        print(json.dumps({k: v for k, v in result.items() if k != "rows"}))
        return 0
    if args.mode == "long":
        w, h = (int(v) for v in args.size.split("x"))
        print(json.dumps(long_procedure(args.synth, args.run, args.work, args.frames, (w, h), args.stride)))
        return 0
    params = ProposalParams(**json.loads(args.params))
    report = []
    for d in args.dirs:
        truth = load_truth(d)
        name = d.name
        prompts, uid_of_prompt = first_prompts(truth)
        run = args.work / name / "run"
        if not (run / "record.json").is_file():
            analyze(truth.video_path, run, prompts)
        decode = decode_only_s(truth.video_path)
        found, seconds, tracks = search_all(truth, run, params)
        scored = score_procedure(truth, tracks, found, uid_of_prompt)
        entry = {"procedure": name, "frames": truth.frame_count, "decode_only_s": round(decode, 2),
                 "search_s": {str(k): round(v, 2) for k, v in seconds.items()}, **scored}
        if args.oracle:
            accepted = [a for row in scored["lesions"] for a in row["accept"]]
            oracle = args.work / name / "oracle"
            analyze(truth.video_path, oracle, prompts + accepted)
            entry["layer4_first_only"] = layer4(run, d)
            entry["layer4_oracle"] = layer4(oracle, d)
        report.append(entry)
        print(summary([entry]), flush=True)
    print("ALL", summary(report))
    print(sweep(report))
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    return 0


def sweep(entries: list[dict], thresholds=(0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7)) -> str:
    """Recall and top-5 precision had proposals under each score threshold been left out."""
    rows = [r for e in entries for r in e["lesions"]]
    to_find = sum(r["to_find"] for r in rows)
    out = []
    for t in thresholds:
        kept = [(r, [s for s in r["scored"] if s[0] >= t]) for r in rows]
        props = sum(len(k) for _, k in kept)
        correct = sum(s[1] for _, k in kept for s in k)
        found = sum(len({s[2] for s in k if s[2] is not None}) for _, k in kept)
        out.append(f"  min_score {t:.2f}: recall {found / max(to_find, 1):.3f}, top-{TOP} precision "
                   f"{correct}/{props} = {correct / max(props, 1):.3f}")
    return "\n".join(out)


def summary(entries: list[dict]) -> str:
    rows = [r for e in entries for r in e["lesions"]]
    to_find, got = sum(r["to_find"] for r in rows), sum(r["found"] for r in rows)
    props, correct = sum(r["proposals"] for r in rows), sum(r["correct"] for r in rows)
    secs = [v for e in entries for v in e["search_s"].values()]
    share = [v / e["decode_only_s"] for e in entries for v in e["search_s"].values()]
    out = (f"{'+'.join(e['procedure'] for e in entries)}: lesions seen >1: {len(rows)}, appearances to find "
           f"{to_find} (reached by the prompted track: {sum(r['reached_by_track'] for r in rows)}), found {got} "
           f"-> recall {got / max(to_find, 1):.3f}; top-{TOP} precision {correct}/{props} = {correct / max(props, 1):.3f}; "
           f"search {sum(secs) / max(len(secs), 1):.2f} s per lesion = {sum(share) / max(len(share), 1):.2f} x decode-only")
    for e in entries:
        if "layer4_oracle" in e:
            out += f"\n  {e['procedure']} Layer 4 at 0.5: first-only {e['layer4_first_only']}, with accepted {e['layer4_oracle']}"
    return out


if __name__ == "__main__":
    raise SystemExit(main())
