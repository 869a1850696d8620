"""Lesion prompts: operator boxes from the API, a JSON prompt file, or a PASCAL VOC XML directory.

REAL-Colon writes one VOC XML per annotated frame (`<filename>002-001_18185.jpg</filename>`, objects
with `name`, `unique_id` and a `bndbox` whose children come in any order). Imports are all-or-nothing:
every bad file is named in one PromptImportError and no prompt of the batch is returned."""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from defusedxml import DefusedXmlException
from defusedxml import ElementTree as SafeET
from pydantic import TypeAdapter, ValidationError

from app.core.fields import INT64_MAX, LABEL_MAX, NAME_MAX, Label, no_control

Box = tuple[float, float, float, float]
SOURCES = ("api", "voc", "json")


class PromptImportError(ValueError):
    """Lists every problem found; `problems` holds (file or item, reason) pairs."""

    def __init__(self, problems: list[tuple[str, str]]):
        self.problems = problems
        lines = "\n  - ".join(f"{where}: {why}" for where, why in problems)
        super().__init__(f"{len(problems)} prompt problem(s), nothing imported:\n  - {lines}")


@dataclass(frozen=True)
class Prompt:
    frame: int  # video frame index
    box: Box  # x0, y0, x1, y1 in source pixels
    label: str | None = None
    source: str = "api"
    unique_id: str | None = None

    def to_json(self) -> dict:
        d = asdict(self)
        d["box"] = [float(v) for v in self.box]
        return d

    @classmethod
    def from_json(cls, d: dict) -> Prompt:
        return cls(frame=int(d["frame"]), box=tuple(float(v) for v in d["box"]), label=d.get("label"),
                   source=d.get("source", "api"), unique_id=d.get("unique_id"))


_LABEL = TypeAdapter(Label)


def check_label(value: object, what: str = "label") -> str | None:
    """The one label rule of every entry point (API body, JSON file, VOC <name>/<unique_id>): the
    shared `Label` type, so a label that the database column or the response cannot hold never gets in."""
    if value is None:
        return None
    if not isinstance(value, str):
        raise ValueError(f"{what} must be a string")
    try:
        return _LABEL.validate_python(value)
    except ValidationError as exc:
        error = exc.errors()[0]
        if error["type"] == "string_too_long":
            raise ValueError(f"{what} is {len(value)} characters long; at most {LABEL_MAX} are allowed") from exc
        raise ValueError(f"{what} {error['msg'].removeprefix('Value error, ')}") from exc


def validate_box(box: object, width: int | None = None, height: int | None = None) -> Box:
    """A finite (x0, y0, x1, y1) with x0 < x1 and y0 < y1, inside the frame when its size is known."""
    if not isinstance(box, (list, tuple)) or len(box) != 4:
        raise ValueError("box must be a list of 4 numbers [x0, y0, x1, y1]")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in box):
        raise ValueError("box values must be numbers")
    try:
        x0, y0, x1, y1 = (float(v) for v in box)
    except OverflowError as exc:  # a JSON integer of hundreds of digits has no float
        raise ValueError("box values must be finite") from exc
    if any(v != v or v in (float("inf"), float("-inf")) for v in (x0, y0, x1, y1)):
        raise ValueError("box values must be finite")
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"box {list(box)} is empty: need x0 < x1 and y0 < y1")
    if x0 < 0 or y0 < 0:
        raise ValueError(f"box {list(box)} has negative coordinates")
    if width is not None and x1 > width:
        raise ValueError(f"box {list(box)} extends past the frame width {width}")
    if height is not None and y1 > height:
        raise ValueError(f"box {list(box)} extends past the frame height {height}")
    return (x0, y0, x1, y1)


def make_prompt(frame: int, box: object, label: str | None = None, source: str = "api",
                unique_id: str | None = None, width: int | None = None, height: int | None = None,
                frame_count: int | None = None) -> Prompt:
    if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
        raise ValueError("frame must be a non-negative integer video frame index")
    if frame_count is not None and frame >= frame_count:
        raise ValueError(f"frame {frame} is beyond the video's {frame_count} frames")
    if frame > INT64_MAX:
        raise ValueError(f"frame must be at most {INT64_MAX}")
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}")
    return Prompt(frame=frame, box=validate_box(box, width, height), label=check_label(label), source=source,
                  unique_id=check_label(unique_id, "unique_id"))


# --- JSON prompt file ------------------------------------------------------------------------------


def parse_prompt_json(data: object, name: str = "prompts", width: int | None = None,
                      height: int | None = None, frame_count: int | None = None) -> list[Prompt]:
    """`[{"frame": int, "box": [x0, y0, x1, y1], "label": str?}]`; unknown keys are an error."""
    if not isinstance(data, list):
        raise PromptImportError([(name, "must be a JSON list of {frame, box, label?} objects")])
    problems: list[tuple[str, str]] = []
    prompts: list[Prompt] = []
    for i, item in enumerate(data):
        where = f"{name}[{i}]"
        if not isinstance(item, dict):
            problems.append((where, "must be an object"))
            continue
        extra = set(item) - {"frame", "box", "label"}
        if extra:
            problems.append((where, f"unknown keys {sorted(extra)}"))
            continue
        if "frame" not in item or "box" not in item:
            problems.append((where, "needs both 'frame' and 'box'"))
            continue
        try:
            prompts.append(make_prompt(item["frame"], item["box"], item.get("label"), "json",
                                       width=width, height=height, frame_count=frame_count))
        except ValueError as exc:
            problems.append((where, str(exc)))
    if problems:
        raise PromptImportError(problems)
    return prompts


def load_prompt_file(path: Path, width: int | None = None, height: int | None = None,
                     frame_count: int | None = None) -> list[Prompt]:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PromptImportError([(path.name, f"not readable JSON ({exc})")]) from exc
    return parse_prompt_json(data, path.name, width, height, frame_count)


# --- PASCAL VOC (REAL-Colon) -----------------------------------------------------------------------

_TRAILING_INT = re.compile(r"(\d+)$")
MAX_XML_BYTES = 1 << 20  # a VOC file is a few hundred bytes; refuse anything absurd before parsing


def _frame_from_name(name: str) -> int | None:
    m = _TRAILING_INT.search(Path(name).stem)
    if not m:
        return None
    if len(m.group(1)) > 19:  # more digits than any int64; int() of thousands of them raises
        raise ValueError(f"the frame number in {name[:80]!r} is out of range")
    return int(m.group(1))


def _text(el, tag: str) -> str | None:
    child = el.find(tag)
    if child is None or child.text is None:
        return None
    return child.text.strip()


def parse_voc_file(path: Path, width: int | None = None, height: int | None = None,
                   frame_count: int | None = None) -> list[Prompt]:
    """Prompts of one VOC file (possibly none: a negative frame). Raises ValueError saying why not."""
    path = Path(path)
    if path.stat().st_size > MAX_XML_BYTES:
        raise ValueError(f"larger than {MAX_XML_BYTES} bytes")
    return parse_voc_bytes(path.read_bytes(), path.name, width, height, frame_count)


def check_part_name(name: str) -> str:
    """The file name of an uploaded VOC part, without the folder a browser's directory upload puts
    before it. It names the file in problems and may carry the frame number, so it must be a plain
    name: not `.` or `..`, no NUL or control character, at most NAME_MAX characters."""
    base = name.replace("\\", "/").rsplit("/", 1)[-1]
    if base in ("", ".", ".."):
        raise ValueError("not a file name")
    try:
        no_control(base)
    except ValueError:
        raise ValueError("the file name holds a NUL or control character") from None
    if len(base) > NAME_MAX:
        raise ValueError(f"the file name is {len(base)} characters long; at most {NAME_MAX} are allowed")
    return base


def _frame_size(size, width: int | None, height: int | None) -> tuple[int | None, int | None]:
    """The frame size the boxes are checked against: the video's when known, else the file's <size>.
    A <size> that names another size than the video's is refused, not rescaled: boxes drawn on another
    rendition of the video (a proxy, a crop) would land somewhere a physician never drew them."""
    if size is None:
        return width, height
    try:
        declared = int(_text(size, "width") or 0) or None, int(_text(size, "height") or 0) or None
    except ValueError as exc:
        raise ValueError(f"bad <size> ({exc})") from exc
    if width is None:
        return declared
    if None not in declared and declared != (width, height):
        raise ValueError(f"<size> is {declared[0]}x{declared[1]} but the video is {width}x{height}; boxes "
                         "are not rescaled: export them for this video's frame size")
    return width, height


def parse_voc_bytes(data: bytes, name: str, width: int | None = None, height: int | None = None,
                    frame_count: int | None = None) -> list[Prompt]:
    """parse_voc_file on a file's bytes; `name` stands for its file name (the frame number's fallback)."""
    if len(data) > MAX_XML_BYTES:
        raise ValueError(f"larger than {MAX_XML_BYTES} bytes")
    try:
        root = SafeET.fromstring(data, forbid_dtd=True)
    except DefusedXmlException as exc:
        raise ValueError(f"refused unsafe XML ({exc.__class__.__name__})") from exc
    except SafeET.ParseError as exc:
        raise ValueError(f"malformed XML ({exc})") from exc
    except (LookupError, ValueError) as exc:  # an encoding Python does not know, or a multi-byte one
        raise ValueError(f"unreadable XML declaration ({exc})") from exc
    if root.tag != "annotation":
        raise ValueError(f"root element is <{root.tag}>, expected <annotation>")
    filename = _text(root, "filename")
    frame = _frame_from_name(filename) if filename else None
    if frame is None:
        frame = _frame_from_name(name)
    if frame is None:
        raise ValueError("no frame number: neither <filename> nor the file name ends in digits")
    width, height = _frame_size(root.find("size"), width, height)
    prompts = []
    for k, obj in enumerate(root.findall("object")):
        bnd = obj.find("bndbox")
        if bnd is None:
            raise ValueError(f"object {k} has no <bndbox>")
        coords = {}
        for tag in ("xmin", "ymin", "xmax", "ymax"):
            raw = _text(bnd, tag)
            if raw is None:
                raise ValueError(f"object {k} <bndbox> lacks <{tag}>")
            try:
                coords[tag] = float(raw)
            except ValueError as exc:
                raise ValueError(f"object {k} <{tag}> is not a number: {raw!r}") from exc
        box = [coords["xmin"], coords["ymin"], coords["xmax"], coords["ymax"]]
        try:
            prompts.append(make_prompt(frame, box, _text(obj, "name"), "voc", _text(obj, "unique_id"),
                                       width=width, height=height, frame_count=frame_count))
        except ValueError as exc:
            raise ValueError(f"object {k}: {exc}") from exc
    return prompts


def load_voc_dir(directory: Path, width: int | None = None, height: int | None = None,
                 frame_count: int | None = None) -> list[Prompt]:
    """Every box of every *.xml in the directory (recursively), sorted by frame; all or nothing."""
    directory = Path(directory)
    if not directory.is_dir():
        raise PromptImportError([(str(directory), "not a directory")])
    files = sorted(p for p in directory.rglob("*") if p.is_file() and p.suffix.lower() == ".xml")
    if not files:
        raise PromptImportError([(str(directory), "holds no .xml files")])
    problems: list[tuple[str, str]] = []
    prompts: list[Prompt] = []
    for path in files:
        try:
            prompts.extend(parse_voc_file(path, width, height, frame_count))
        except (ValueError, OSError) as exc:
            problems.append((str(path.relative_to(directory)), str(exc)))
    if problems:
        raise PromptImportError(problems)
    return sorted(prompts, key=lambda p: (p.frame, p.unique_id or "", p.box))


def is_voc_name(name: str) -> bool:
    return name.lower().endswith(".xml")


def load_voc_parts(parts: Sequence[tuple[str, bytes]], width: int | None = None, height: int | None = None,
                   frame_count: int | None = None) -> list[Prompt]:
    """load_voc_dir over uploaded (file name, bytes) pairs: parsed in memory, never written under a
    name the client chose. As in a directory, parts not named *.xml are passed over. All or nothing;
    every bad part is named."""
    problems: list[tuple[str, str]] = []
    prompts: list[Prompt] = []
    seen = 0
    for i, (name, data) in enumerate(parts):
        try:
            base = check_part_name(name)
        except ValueError as exc:
            shown = name if len(name) <= NAME_MAX else name[:40] + "..."
            problems.append((f"part {i} {ascii(shown)}", str(exc)))
            continue
        if not is_voc_name(base):
            continue
        seen += 1
        try:
            prompts.extend(parse_voc_bytes(data, base, width, height, frame_count))
        except ValueError as exc:
            problems.append((base, str(exc)))
    if not seen and not problems:
        problems.append(("files", "no .xml files were sent"))
    if problems:
        raise PromptImportError(problems)
    return sorted(prompts, key=lambda p: (p.frame, p.unique_id or "", p.box))


# A lesion unboxed for a frame or two (blur, a fold passing over it, a skipped frame) is still the same
# appearance: a new seed there would start a second track of it. The same gap that app.synth and the
# tracking evaluation use to tell appearances apart (SynthConfig.observation_gap_frames).
APPEARANCE_GAP_FRAMES = 3


def seed_prompts(prompts: Iterable[Prompt], max_gap: int = APPEARANCE_GAP_FRAMES, min_area_share: float = 0.25,
                 width: int | None = None, height: int | None = None,
                 border_px: float = 2.0) -> list[Prompt]:
    """One seed box per appearance: per unique_id (or label when absent), a box whose frame follows the
    previous box of that id by more than `max_gap` frames starts a new appearance; the appearance is
    seeded with its first box whose area is at least `min_area_share` of the appearance's largest.

    A VOC directory boxes a lesion on every frame it is visible; tracking each box would give
    thousands of copies of one track. The very first box of an appearance is often a sliver at the
    edge of the view, where a tracker has almost nothing to hold on to (share 0 keeps it); the
    largest box (share 1) is the lesion in full view, but propagating back from there into the
    shrinking edge view drifts. A box early in the appearance that is already a fair size is the
    compromise.

    With the frame size given, boxes within `border_px` of the image edge are passed over when the
    appearance has any box clear of it (share and largest then count among those only). A box cut by
    the edge is a lesion sliding in or out of view, usually fast: its outline is the frame's, not the
    lesion's, and the flow there has no data on one side, so a track seeded on it is lost within a
    few frames; a physician draws the box where the lesion is in view."""
    area = lambda p: (p.box[2] - p.box[0]) * (p.box[3] - p.box[1])  # noqa: E731

    def clear(p: Prompt) -> bool:
        x0, y0, x1, y1 = p.box
        return (x0 > border_px and y0 > border_px and x1 < width - border_px and y1 < height - border_px)

    runs: dict[str, list[list[Prompt]]] = {}
    last: dict[str, int] = {}
    for p in sorted(prompts, key=lambda p: p.frame):
        key = p.unique_id or p.label or f"anon:{p.frame}:{p.box}"
        if key not in last or p.frame - last[key] > max_gap:
            runs.setdefault(key, []).append([])
        runs[key][-1].append(p)
        last[key] = p.frame
    seeds = []
    for appearances in runs.values():
        for run in appearances:
            if width is not None and height is not None:
                run = [p for p in run if clear(p)] or run
            floor = min_area_share * max(area(p) for p in run)
            seeds.append(next(p for p in run if area(p) >= floor))
    return sorted(seeds, key=lambda p: (p.frame, p.unique_id or ""))
