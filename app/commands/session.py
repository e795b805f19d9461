"""``ltstudio session info PATH``, ``ltstudio session resume PATH`` and ``ltstudio session
import …`` (`app.commands._session_import`)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from app.commands import CommandError, emit
from app.commands._arguments import add_subcommands, finish_command
from app.commands._session_import import add_import_parser
from app.commands.acquire import result_text, run_acquisition
from devices.acquisition import AcquisitionError, resume_session
from devices.errors import ProfileError
from devices.plans.library import PlanError, PlanSpec, dry_run, make_plan
from devices.profile import parse_profile
from processing.io.session import SessionError, SessionReader, open_session


def register(subparsers) -> None:
    sub = add_subcommands(subparsers, "session", "inspect or resume a recorded session")
    info = sub.add_parser("info", help="frames, steps done, complete or not, plan")
    info.add_argument("path", type=Path, metavar="PATH", help="session folder")
    info.add_argument("--verify", action="store_true",
                      help="also read every logged frame back and check its crc32")
    finish_command(info, session_info)
    resume = sub.add_parser("resume", help="continue an interrupted plan at its first "
                                           "unfinished step, on the session's stored profile")
    resume.add_argument("path", type=Path, metavar="PATH", help="session folder")
    finish_command(resume, session_resume)
    add_import_parser(sub)


def _open(path: Path) -> SessionReader:
    try:
        return open_session(path)
    except SessionError as exc:
        raise CommandError(str(exc)) from None


def _planned_summary(reader: SessionReader):
    from processing.io.image_import import PLAN_NAME

    if reader.plan.get("name") == PLAN_NAME:
        raise CommandError(f"{reader.path}: {reader.plan.get('note', 'imported')}; there is "
                           "no plan to rebuild or resume")
    try:
        spec = PlanSpec.from_json(reader.plan, f"{reader.path} attribute 'plan'")
        return dry_run(make_plan(spec))
    except PlanError as exc:
        raise CommandError(f"{reader.path}: the stored plan cannot be rebuilt: {exc}") from None


def session_info(args: argparse.Namespace) -> int:
    reader = _open(args.path)
    data: dict[str, Any] = {
        "session": str(reader.path), "frames": reader.frames_written,
        "steps_done": reader.steps_done, "total_steps": None, "complete": reader.complete,
        "plan": {"name": reader.plan.get("name"), "params": reader.plan.get("params", {})},
        "frame_shape": list(reader.frame_shape) if reader.frame_shape else None,
        "dtype": str(reader.dtype) if reader.dtype is not None else None,
        "created": reader.attributes["created"],
        "software_version": reader.attributes["software_version"],
        "torn_last_line": reader.step_log.truncated_tail,
    }
    try:
        summary = _planned_summary(reader)
        data.update(total_steps=summary.steps, planned_frames=summary.captures,
                    counts_estimated=summary.counts_estimated)
    except CommandError as exc:  # info still describes a session whose plan is unknown here
        if reader.plan.get("name") == "import":
            data.update(total_steps=reader.steps_done, planned_frames=reader.frames_written,
                        imported_from=reader.plan.get("imported_from"))
        else:
            data["plan_error"] = str(exc)
    chunks = reader.check_chunks()             # cheap: file sizes and stored-byte CRCs
    data["missing_frames"] = chunks.missing
    data["damaged_frames"] = chunks.corrupt
    ok = chunks.ok
    if args.verify:
        check = reader.verify()
        data["verify"] = {"checked": check.checked, "corrupt": check.corrupt,
                          "missing": check.missing}
        ok = ok and check.ok
    emit(data, args.json, _info_text)
    return 0 if ok else 1


def _info_text(data: dict[str, Any]) -> str:
    total = data["total_steps"] if data["total_steps"] is not None else "?"
    planned = data.get("planned_frames", "?")
    state = ("complete" if data["complete"] else
             f"incomplete — continue with `ltstudio session resume {data['session']}`")
    if data["missing_frames"] or data["damaged_frames"]:
        state = "DAMAGED — " + state
    lines = [f"session   {data['session']}",
             f"plan      {data['plan']['name']} {json.dumps(data['plan']['params'])}",
             f"frames    {data['frames']} of {planned} planned"
             + (f", {data['frame_shape']} {data['dtype']}" if data["frame_shape"] else ""),
             f"steps     {data['steps_done']} of {total} done, {state}",
             f"created   {data['created']} (light-transport-studio {data['software_version']})"]
    if data["missing_frames"]:
        lines.append(f"MISSING   frame(s) {data['missing_frames']} are logged but not in the "
                     "store")
    if data["damaged_frames"]:
        lines.append(f"DAMAGED   frame(s) {data['damaged_frames']}: their stored chunks changed "
                     "since they were recorded")
    if "plan_error" in data:
        lines.append(f"warning   {data['plan_error']}")
    if "verify" in data:
        corrupt = data["verify"]["corrupt"]
        lines.append(f"verify    {data['verify']['checked']} frames checked, "
                     + (f"CORRUPT: {corrupt}" if corrupt else "all intact"))
    return "\n".join(lines)


def session_resume(args: argparse.Namespace) -> int:
    reader = _open(args.path)
    if reader.plan.get("name") == "import":
        _planned_summary(reader)                 # refuses: an import has no plan to resume
    try:
        profile = parse_profile(reader.profile, f"{reader.path} (stored profile)")
    except ProfileError as exc:
        raise CommandError(str(exc)) from None
    if reader.complete:
        raise CommandError(f"{reader.path}: session is already complete "
                           f"({reader.frames_written} frames)")
    summary = _planned_summary(reader)

    def reopen():
        try:
            return resume_session(reader.path)
        except AcquisitionError as exc:
            raise CommandError(str(exc)) from None

    result = run_acquisition(profile, summary.roles, reopen)
    emit(result, args.json, result_text)
    return 0 if result["complete"] else 1
