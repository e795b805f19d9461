"""``ltstudio waves render|bench|check-frequencies``: wave synthesis headless (seed ch. 5)."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from app.commands import CommandError, emit
from app.commands._arguments import add_subcommands, finish_command
from devices.audio.engine import MultisineEngine, benchmark, render_offline
from processing.io.atomic import WriteError, atomic_path, check_writable
from processing.waves.actuators import ActuatorProfileError, load_actuator
from processing.waves.frequencies import check_frequencies
from processing.waves.synthesis import SynthesisPlan, plan_synthesis

ACTUATOR_ALIASES = {"small": "small", "tank": "tank"}


def register(subparsers) -> None:
    sub = add_subcommands(subparsers, "waves", "wave-synthesis audio for the water-wave display")
    render = sub.add_parser("render", help="render the stereo drive signal to a WAV file")
    render.add_argument("--alpha-x", type=float, required=True, help="Ward α along x")
    render.add_argument("--alpha-y", type=float, required=True, help="Ward α along y")
    render.add_argument("--terms", type=int, default=5, help="sines per axis (default 5)")
    render.add_argument("--actuator", default="small",
                        help="actuator profile: small, tank or a .toml file")
    render.add_argument("--seconds", type=float, default=10.0)
    render.add_argument("--samplerate", type=int, default=48000)
    render.add_argument("--seed", type=int, default=1, help="start phases (default 1)")
    render.add_argument("--out", type=Path, required=True, metavar="FILE.wav")
    render.add_argument("--at", type=float, default=None, metavar="SECONDS",
                        help="apply --then-alpha-x/--then-alpha-y at this time (ramped)")
    render.add_argument("--then-alpha-x", type=float, default=None)
    render.add_argument("--then-alpha-y", type=float, default=None)
    render.add_argument("--clip", action="store_true",
                        help="render even when the α needs more than full scale (hard clip)")
    finish_command(render, waves_render)
    bench = sub.add_parser("bench", help="CPU time of the audio callback per second of audio")
    finish_command(bench, waves_bench)
    check = sub.add_parser("check-frequencies",
                           help="reject frequency sets with small-integer relations")
    check.add_argument("frequencies", type=float, nargs="+", metavar="HZ",
                       help="x frequencies (then --y for the y axis)")
    check.add_argument("--y", type=float, nargs="*", default=[], metavar="HZ",
                       help="y-axis frequencies, checked together with the x ones")
    check.add_argument("--averaging-time", type=float, default=4.0, metavar="SECONDS",
                       help="averaging time T; tolerance 1/T (default 4 s → 0.25 Hz)")
    check.add_argument("--max-order", type=int, default=4,
                       help="largest Σ|c| of a relation (default 4: moments up to kurtosis)")
    finish_command(check, waves_check)


def _actuator(name: str):
    try:
        return load_actuator(ACTUATOR_ALIASES.get(name, name))
    except ActuatorProfileError as exc:
        raise CommandError(str(exc)) from None


def _plan(args, alpha_x: float, alpha_y: float, actuator) -> SynthesisPlan:
    try:
        return plan_synthesis(alpha_x, alpha_y, actuator=actuator, terms=args.terms,
                              seed=args.seed)
    except ValueError as exc:
        raise CommandError(str(exc)) from None


def _axes(plan: SynthesisPlan, attribute: str) -> dict[str, list[float]]:
    return {name: [float(v) for v in getattr(axis, attribute)]
            for name, axis in zip("xy", plan.axes)}


def waves_render(args: argparse.Namespace) -> int:
    if not args.seconds > 0 or args.samplerate < 1000:
        raise CommandError(f"--seconds must be > 0 and --samplerate ≥ 1000, got "
                           f"{args.seconds!r}, {args.samplerate!r}")
    changing = args.then_alpha_x is not None or args.then_alpha_y is not None
    if changing != (args.at is not None):
        raise CommandError("--at and --then-alpha-x/--then-alpha-y go together")
    actuator = _actuator(args.actuator)
    try:
        check_writable(args.out)
    except WriteError as exc:
        raise CommandError(str(exc)) from None
    plan = _plan(args, args.alpha_x, args.alpha_y, actuator)
    plans = [plan]
    later = None
    if changing:
        if not 0 <= args.at < args.seconds:
            raise CommandError(f"--at must lie within the render (0 … {args.seconds} s), "
                               f"got {args.at!r}")
        later = _plan(args, args.then_alpha_x if args.then_alpha_x is not None else args.alpha_x,
                      args.then_alpha_y if args.then_alpha_y is not None else args.alpha_y,
                      actuator)
        plans.append(later)
    for candidate in plans:
        if not candidate.fits and not args.clip:
            raise CommandError(f"{candidate.headroom_message()} (or pass --clip to render "
                               "clipped)")
    top = max(len(plan.x.frequencies_hz), len(plan.y.frequencies_hz))
    engine = MultisineEngine(args.samplerate, max_terms=max(top, 1))
    freqs, amps, phases = plan.channel_arrays()
    engine.reset(freqs, amps, phases)
    engine.fade_in()
    events = []
    if later is not None:
        f2, a2, _ = later.channel_arrays()
        events.append((int(round(args.at * args.samplerate)), lambda: engine.set_terms(f2, a2)))
    frames = int(round(args.seconds * args.samplerate))
    audio = render_offline(engine, frames, blocksize=256, events=events)
    clipped = bool(np.any(np.abs(audio) > 1.0))
    np.clip(audio, -1.0, 1.0, out=audio)
    from scipy.io import wavfile
    try:
        with atomic_path(args.out) as temporary:
            wavfile.write(temporary, args.samplerate, audio)
    except WriteError as exc:
        raise CommandError(str(exc)) from None
    data: dict[str, Any] = {
        "out": str(args.out), "seconds": args.seconds, "samplerate": args.samplerate,
        "actuator": actuator.key, "terms": args.terms, "seed": args.seed,
        "frequencies_hz": _axes(plan, "frequencies_hz"),
        "audio_amplitudes": _axes(plan, "audio_amplitudes"),
        "gains_m_per_unit": _axes(plan, "gains_m_per_unit"),
        "wave_numbers_per_m": _axes(plan, "wave_numbers_per_m"),
        "rho": {"x": [plan.x.rho] * plan.x.terms, "y": [plan.y.rho] * plan.y.terms},
        "sigma_rad": {"x": plan.x.sigma_rad, "y": plan.y.sigma_rad},
        "peak_level": float(np.max(np.abs(audio))) if len(audio) else 0.0,
        "clipped": clipped, "headroom": plan.headroom_message(),
        "warnings": list(plan.warnings),
    }
    if later is not None:
        data["change"] = {"at_s": args.at, "audio_amplitudes": _axes(later, "audio_amplitudes"),
                          "sigma_rad": {"x": later.x.sigma_rad, "y": later.y.sigma_rad},
                          "ramp_s": engine.ramp_s}
    emit(data, args.json, _render_text)
    return 0


def _render_text(data: dict[str, Any]) -> str:
    lines = [f"wrote {data['out']}: {data['seconds']} s at {data['samplerate']} Hz, "
             f"actuator {data['actuator']}, peak {data['peak_level']:.3f}"
             + (" (CLIPPED)" if data["clipped"] else "")]
    for axis in "xy":
        terms = ", ".join(f"{f:g} Hz × {a:.4f}" for f, a in
                          zip(data["frequencies_hz"][axis], data["audio_amplitudes"][axis]))
        lines.append(f"{axis}: σ = {data['sigma_rad'][axis]:.4f} rad, "
                     f"ρ = {data['rho'][axis][0]:.4f}: {terms}")
    lines += [f"warning: {w}" for w in data["warnings"]]
    return "\n".join(lines)


def waves_bench(args: argparse.Namespace) -> int:
    result = benchmark()
    emit(result, args.json, lambda d: (f"{d['cpu_ms_per_s']:.1f} ms of CPU per second of "
                                       f"stereo audio ({d['terms_per_channel']} terms per "
                                       f"channel, {d['blocksize']}-frame blocks at "
                                       f"{d['samplerate']} Hz)"))
    return 0


def waves_check(args: argparse.Namespace) -> int:
    if not args.averaging_time > 0:
        raise CommandError(f"--averaging-time must be > 0, got {args.averaging_time!r}")
    try:
        verdict = check_frequencies(args.frequencies, args.y,
                                    averaging_time_s=args.averaging_time,
                                    max_order=args.max_order)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    data = {"frequencies_hz": {"x": args.frequencies, "y": args.y}, **verdict.to_json()}
    emit(data, args.json, lambda d: d["verdict"])
    return 0 if verdict.ok else 1
