"""The markdown documents of a recording: scenario, summary, road and channel list."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import rerun as rr
from rerun.chunk import Chunk

from mjcoop.outputs.rerun.series import _static_chunk
from mjcoop.outputs.rerun.style import TIMELINE, _surface_rgb

# --- markdown ----------------------------------------------------------------------


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, np.generic):
        return _fmt(v.item())
    if isinstance(v, (list, tuple)) and all(isinstance(x, (int, float, np.generic)) for x in v):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v).replace("|", "\\|").replace("\n", " ")


def _dict_md(d: Mapping[str, Any], level: int = 2) -> str:
    flat = [(k, v) for k, v in d.items() if not isinstance(v, Mapping)]
    nested = [(k, v) for k, v in d.items() if isinstance(v, Mapping)]
    lines: list[str] = []
    if flat:
        lines += ["| key | value |", "|---|---|"]
        lines += [f"| {k} | {_fmt(v)} |" for k, v in flat]
        lines.append("")
    for k, v in nested:
        lines += [f"{'#' * min(level, 6)} {k}", "", _dict_md(v, level + 1)]
    return "\n".join(lines)


def _scenario_md(result: Any) -> str:
    scenario = getattr(result, "scenario", None)
    to_dict = getattr(scenario, "to_dict", None)
    if callable(to_dict):
        d = to_dict()
        body = _dict_md(d) if isinstance(d, Mapping) else f"```\n{d!r}\n```"
    else:
        body = f"```\n{scenario!r}\n```"
    return f"# Scenario\n\n{body}\n"


def _summary_md(result: Any) -> str:
    summary = getattr(result, "summary", {}) or {}
    return "# Summary\n\n" + (_dict_md(summary) if summary else "(empty)\n")


def _road_md(patches: list[Mapping[str, Any]]) -> str:
    lines = [
        "# Road",
        "",
        "| start [m] | end [m] | side | surface | peak mu | colour |",
        "|---|---|---|---|---|---|",
    ]
    for p in patches:
        r, g, b = _surface_rgb(p.get("surface", ""))
        lines.append(
            f"| {_fmt(float(p['start_m']))} | {_fmt(float(p['end_m']))} | {p.get('side', 'both')} "
            f"| {p.get('surface', '')} | {_fmt(float(p.get('peak_mu', float('nan'))))} "
            f"| #{r:02x}{g:02x}{b:02x} |"
        )
    return "\n".join(lines) + "\n"


def _channels_md(names: Mapping[str, str]) -> str:
    lines = [
        "# Channels",
        "",
        f"Timeline `{TIMELINE}` (duration). Speeds in km/h, pressures in bar, else SI.",
        "",
        "| entity | series |",
        "|---|---|",
    ]
    lines += [f"| `{k}` | {v} |" for k, v in names.items()]
    return "\n".join(lines) + "\n"


def _text_chunk(path: str, markdown: str) -> Chunk:
    return _static_chunk(path, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN))


def _log_texts(rec: rr.RecordingStream, p: str, result: Any, written: Mapping[str, str]) -> None:
    docs = (("scenario", _scenario_md(result)), ("summary", _summary_md(result)),
            ("road", _road_md(getattr(result, "road_patches", []) or [])),
            ("channels", _channels_md(written)))
    rec.send_chunks([_text_chunk(f"{p}info/{name}", md) for name, md in docs])
