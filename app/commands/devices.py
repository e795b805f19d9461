"""``ltstudio devices``: the plugin registry; ``ltstudio devices check``: test a profile's devices."""
from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from app.commands import CommandError, emit
from app.commands._arguments import finish_command
from devices.errors import DeviceError, PluginError, ProfileError
from devices.manager import DeviceManager
from devices.profile import load_profile
from devices.registry import discover


def register(subparsers) -> None:
    parser = subparsers.add_parser("devices", help="list device plugins, or check a profile")
    finish_command(parser, list_plugins)
    sub = parser.add_subparsers(dest="devices_command", metavar="SUBCOMMAND",
                                parser_class=type(parser))
    check = sub.add_parser("check", help="connect every role of a profile and run its self-test")
    check.add_argument("--profile", type=Path, default=None,
                       help="device profile (TOML); default: the virtual rig")
    finish_command(check, check_profile)


def list_plugins(args: argparse.Namespace) -> int:
    try:
        plugins = discover(refresh=True)
    except PluginError as exc:
        raise CommandError(str(exc)) from None
    data = {"plugins": [p.to_json() for p in plugins.values()]}
    emit(data, args.json, _plugins_text)
    return 0


def _plugins_text(data: dict[str, Any]) -> str:
    lines = [f"{'plugin':22} {'kind':16} {'roles':30} health"]
    for p in data["plugins"]:
        roles = ",".join(p["roles"]) or "-"
        health = "ok" if p["health"] == "ok" else f"IMPORT ERROR: {p['error']}"
        lines.append(f"{p['name']:22} {p['kind'] or '?':16} {roles:30} {health}")
    return "\n".join(lines)


def check_profile(args: argparse.Namespace) -> int:
    from resources import VIRTUAL_PROFILE

    try:
        profile = load_profile(args.profile or VIRTUAL_PROFILE)
    except ProfileError as exc:
        raise CommandError(str(exc)) from None
    manager = DeviceManager(profile)
    results: dict[str, Any] = {}
    try:
        for role, config in profile.roles.items():
            start = time.perf_counter()
            slot = manager.connect(role)
            entry: dict[str, Any] = {"plugin": config.plugin, "url": config.url}
            if slot.state != "connected":
                entry.update(status="error", error=slot.error)
            else:
                try:
                    entry.update(status="ok", identity=slot.identity,
                                 self_test=slot.device.self_test())
                except (DeviceError, OSError, ValueError) as exc:
                    entry.update(status="error", error=f"{type(exc).__name__}: {exc}")
            entry["seconds"] = round(time.perf_counter() - start, 3)
            results[role] = entry
    finally:
        manager.close_all()
    ok = all(r["status"] == "ok" for r in results.values())
    emit({"profile": str(profile.source), "ok": ok, "roles": results}, args.json, _check_text)
    return 0 if ok else 1


def _check_text(data: dict[str, Any]) -> str:
    lines = [f"profile {data['profile']}"]
    for role, r in data["roles"].items():
        detail = r.get("identity") if r["status"] == "ok" else r.get("error")
        lines.append(f"{role:16} {r['plugin']:20} {r['status']:6} {detail}")
    lines.append("all roles ok" if data["ok"] else "some roles FAILED")
    return "\n".join(lines)
