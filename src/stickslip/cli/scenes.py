"""``stickslip scenes`` (the presets) and ``stickslip show`` (a scene resolved, as TOML)."""

from __future__ import annotations

import argparse
import sys

from ..scene import FP_SPECS, key_help, load_scene, preset_names, scene_to_toml


def load(args):
    """The scene of a command's ``scene`` argument and ``--set`` overrides."""
    return load_scene(args.scene, list(args.set or []))


def scene_args(p) -> None:
    """The ``scene`` argument and ``--set`` of the commands that take a scene."""
    p.add_argument("scene", help="a preset name (see `stickslip scenes`) or a TOML path")
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="override a key, each key once; a comma list is a sweep (V=0.001,0.01)",
    )


def cmd_scenes(args) -> int:
    for name in preset_names():
        scene = load_scene(name)
        print(f"{name:22s} {scene.description}")
    return 0


def cmd_show(args) -> int:
    sys.stdout.write(scene_to_toml(load(args), comments=True))
    return 0


def fp_keys_help() -> str:
    lines = [
        "Fokker-Planck keys (--set fp.KEY=VALUE; `stickslip show` prints them with their values):"
    ]
    for key, spec in FP_SPECS.items():
        lines.append(f"  fp.{key:<8} {key_help(spec)}; default {spec.default!r}")
    return "\n".join(lines)


def register(sub) -> None:
    """Add ``scenes`` and ``show`` to the command line's subparsers."""
    sub.add_parser("scenes", help="list the built-in scenes").set_defaults(func=cmd_scenes)
    show = sub.add_parser(
        "show",
        help="print a scene resolved, as TOML, every key explained",
        epilog=fp_keys_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    scene_args(show)
    show.set_defaults(func=cmd_show)
