"""`lesionmap demo`: a synthetic procedure with re-observed lesions, every stage run on it, a demo
login printed, and the review tool served. A second run reuses what the first one made."""

from __future__ import annotations

import argparse
import os
import secrets
import subprocess
import sys
from pathlib import Path

NAME = "demo"
HELP = "Generate a synthetic procedure, run every stage, create a demo user and serve the UI"
DEMO_EMAIL = "demo@lesionmap.local"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=900, help="synthetic procedure length (default 900)")
    parser.add_argument("--size", default="320x280", help="frame size WxH (default 320x280)")
    parser.add_argument("--lesions", type=int, default=4)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--no-serve", action="store_true", help="prepare the demo and exit")
    parser.add_argument("--prepare", action="store_true", help=argparse.SUPPRESS)  # the in-process step


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise ValueError(f"--size must look like 320x280, not {text!r}") from exc
    return w, h


def synth_dir(args: argparse.Namespace) -> Path:
    from app.core.config import get_settings

    w, h = _size(args.size)
    return get_settings().data_dir / "demo" / f"synth-s{args.seed}-f{args.frames}-{w}x{h}-l{args.lesions}"


def ensure_synthetic(args: argparse.Namespace) -> Path:
    from app.synth import SynthConfig, generate

    out = synth_dir(args)
    if (out / "manifest.json").is_file():
        print(f"demo: reusing the synthetic procedure in {out}", flush=True)
        return out
    w, h = _size(args.size)
    print(f"demo: rendering a {args.frames}-frame synthetic procedure ({w}x{h}, {args.lesions} lesions)…",
          flush=True)
    # speed="fast" (about 1 mm per withdrawal frame, several times real video): at the realistic speed
    # 900 frames cover only about 100 mm of colon, and the demo should show revisits, re-observed
    # lesions and a multi-segment route in a procedure that renders and analyses in a few minutes.
    generate(SynthConfig(frames=args.frames, width=w, height=h, lesions=args.lesions, seed=args.seed, speed="fast"),
             out)
    return out


def demo_login() -> tuple[str, str]:
    from app.services.users import create_user

    password = secrets.token_urlsafe(9)
    create_user(DEMO_EMAIL, password, role="physician", name="Demo physician", update=True)
    return DEMO_EMAIL, password


def prepare(args: argparse.Namespace) -> int:
    """Register the video, import its VOC boxes as prompts, and run every stage (immediate queue)."""
    from sqlmodel import select

    from app.core.config import get_settings
    from app.core.db import session_scope
    from app.models import LesionPrompt, Procedure, User
    from app.pipeline.tracking.prompts import load_voc_dir, seed_prompts
    from app.services.procedures import live, register_video
    from app.services.uploads import store_file
    from app.synth import load_truth
    from app.workers.runner import enqueue

    settings = get_settings()
    truth = load_truth(synth_dir(args))
    stored = store_file(settings, truth.video_path)
    with session_scope() as session:
        if session.exec(live(select(Procedure)).where(Procedure.sha256 == stored.sha256)).first():
            stored.staged.unlink()  # the copy made to check; the procedure holds the video already
            print("demo: the demo procedure is already analysed", flush=True)
            return 0
        user = session.exec(select(User).where(User.email == DEMO_EMAIL)).one()
        print("demo: ingest and Layer 1 (topology, revisits)…", flush=True)
        procedure, _ = register_video(session, settings, user.id, stored, truth.video_path.name,
                                      "Demo procedure (synthetic)")
        # The dataset's boxes are the prompts, as the paper used REAL-Colon's: the first box of each
        # appearance seeds a track (the ids in the files are never read by a stage).
        prompts = seed_prompts(load_voc_dir(truth.voc_dir, procedure.width, procedure.height,
                                            procedure.frame_count), width=procedure.width, height=procedure.height)
        session.add_all(LesionPrompt(procedure_id=procedure.id, frame=p.frame, x0=p.box[0], y0=p.box[1],
                                     x1=p.box[2], y1=p.box[3], label="polyp", source="voc", unique_id=p.unique_id,
                                     created_by=user.id) for p in prompts)
        session.commit()
        print(f"demo: Layers 2-4 for {len(prompts)} prompts (tracks, local 3D, identity)…", flush=True)
        job = enqueue(session, procedure.id, "tracking")
        session.refresh(job)
        print(f"demo: tracking {job.status}: {job.message or job.error}", flush=True)
        print("demo: evaluating against the synthetic ground truth (the Reports page)…", flush=True)
        evaluate_procedure(procedure, synth_dir(args))
    return 0


def evaluate_procedure(procedure, gt_dir: Path) -> None:
    """The paper's tables and figures for a procedure whose ground truth is known."""
    from app.core.config import get_settings
    from app.evaluation.run import evaluate_run
    from app.services.artifacts import evaluation_dir
    from app.stores.database import DatabaseStore

    settings = get_settings()
    evaluate_run(argparse.Namespace(run_dir=None, gt=gt_dir, out=evaluation_dir(settings, procedure),
                                    arc_tolerance_mm=None, depth=None, depth_frames=None, depth_tracks=None,
                                    engine=None),
                 log=lambda message: None, store=DatabaseStore(settings, procedure.id))


def run(args: argparse.Namespace) -> int:
    from app.commands.serve import serve
    from app.core.migrate import upgrade

    if args.prepare:
        return prepare(args)
    ensure_synthetic(args)
    upgrade()
    email, password = demo_login()
    env = {**os.environ, "LESIONMAP_QUEUE_BACKEND": "immediate"}
    step = [sys.executable, "-m", "app.cli", "demo", "--prepare", "--frames", str(args.frames), "--size", args.size,
            "--lesions", str(args.lesions), "--seed", str(args.seed)]
    if subprocess.run(step, env=env).returncode != 0:
        raise ValueError("preparing the demo failed (see above)")
    print(f"\n  demo login: {email}  password: {password}\n", flush=True)
    if args.no_serve:
        return 0
    return serve(args.host, args.port, start_worker=True)
