"""Command line: ``python -m solutions render SCENE -o OUT.png [--width W --height H --spp N]
[--[no-]cutoff] [--[no-]skip-back-lights]``.

Prints one line (time and ray counts) and exits with status 0; a bad scene file or option
prints ``error: ...`` naming the file and key on stderr and exits with status 2.
"""
from __future__ import annotations

import argparse
import sys


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The ``render`` command line parser."""
    parser = argparse.ArgumentParser(prog="python -m solutions",
                                     description="The course's reference ray tracer.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("render", help="render a scene file to PNG",
                       description="Render a scene file (assets/scenes/*.json) to a PNG image.")
    r.add_argument("scene", help="scene file (JSON)")
    r.add_argument("-o", "--output", required=True, metavar="OUT.png", help="PNG file to write")
    r.add_argument("--width", type=_positive_int, help="image width (default: the scene's)")
    r.add_argument("--height", type=_positive_int, help="image height (default: the scene's)")
    r.add_argument("--spp", type=_positive_int, help="samples per pixel (default: the scene's)")
    r.add_argument("--cutoff", action=argparse.BooleanOptionalAction, default=None,
                   help="stop paths that cannot change an 8-bit pixel; --no-cutoff traces every path "
                        "to max_depth (default: the scene's render.cutoff, on)")
    r.add_argument("--skip-back-lights", action=argparse.BooleanOptionalAction, default=None,
                   help="no shadow rays toward lights behind the surface, in phong shading where they "
                        "give nothing (default: the scene's render.skip_back_lights, on)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line on ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    args = build_parser().parse_args(argv)
    from .image import save_png
    from .render import render
    from .scene import load_scene

    try:
        scene = load_scene(args.scene)
        image, stats = render(scene, args.width, args.height, args.spp, cutoff=args.cutoff,
                              skip_back_lights=args.skip_back_lights)
        save_png(args.output, image)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    h, w = image.shape[:2]
    print(f"{args.output}: {w}x{h}, {stats.summary()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
