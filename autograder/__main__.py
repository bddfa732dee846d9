"""``python -m autograder grade PATH... [--chapter NN] [--out DIR] [--jobs N] [--timeout S]
[--regrade] [--hidden-seed N | --config FILE] [--unsafe-no-sandbox]``; ``python -m autograder cases build``."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m autograder")
    sub = p.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("grade", help="grade notebooks, .py files or folders of submissions")
    g.add_argument("paths", nargs="+", metavar="PATH")
    g.add_argument("--chapter", default=None, help="01..06 (default: from the file name or its exercises)")
    g.add_argument("--out", default="graded", help="output folder (default: ./graded)")
    g.add_argument("--jobs", type=int, default=1)
    g.add_argument("--timeout", type=float, default=None, help="seconds per exercise")
    g.add_argument("--regrade", action="store_true", help="grade again what already has results.json")
    g.add_argument("--hidden-seed", type=int, default=None,
                   help="instructor seed of the hidden cases. Prefer the environment variable AUTOGRADER_HIDDEN_SEED "
                        "or --config: a seed on the command line is visible to every process on the machine "
                        "(/proc/<pid>/cmdline, ps). Without a seed only the public cases are graded.")
    g.add_argument("--config", default=None, help="JSON file with {\"hidden_seed\": N} (keep it readable by you only)")
    g.add_argument("--no-images", action="store_true", help="skip the image checks")
    g.add_argument("--unsafe-no-sandbox", action="store_true",
                   help="run learner code WITHOUT the sandbox, with your own permissions: only for work you trust "
                        "(e.g. your own solutions) on a machine where the sandbox is unavailable")
    g.add_argument("--quiet", action="store_true")
    r = sub.add_parser("references", help="render the image checks' references into assets/reference/")
    r.add_argument("--out", default=None)
    c = sub.add_parser("cases", help="build / count the public cases")
    c.add_argument("rest", nargs=argparse.REMAINDER)
    gs = sub.add_parser("gradescope", help="build a Gradescope autograder.zip, or run it (inside the container)")
    gs.add_argument("rest", nargs=argparse.REMAINDER)
    a = p.parse_args(argv)
    if a.cmd == "gradescope":
        from .gradescope import main as gradescope_main
        return gradescope_main(a.rest)
    if a.cmd == "cases":
        from .cases import main as cases_main
        return cases_main(a.rest)
    if a.cmd == "references":
        from .config import CHAPTERS, REFERENCE_DIR
        from .grade import render_reference
        from .selfcheck import _png
        out = a.out or str(REFERENCE_DIR)
        os.makedirs(out, exist_ok=True)
        for ch in CHAPTERS.values():
            for check in ch.images:
                path = os.path.join(out, check.reference)
                with open(path, "wb") as f:
                    f.write(_png(render_reference(check)))
                print(path)
        return 0
    from .grade import NoSandbox, grade_batch, limits_with
    seed = a.hidden_seed
    if seed is None and a.config:
        with open(a.config) as f:
            seed = json.load(f).get("hidden_seed")
    if seed is None and os.environ.get("AUTOGRADER_HIDDEN_SEED"):
        try:
            seed = int(os.environ["AUTOGRADER_HIDDEN_SEED"])
        except ValueError:
            print("AUTOGRADER_HIDDEN_SEED must be an integer", file=sys.stderr)
            return 2
    if seed is None:
        print("warning: no hidden seed: grading on the public cases only; learners can see these cases. "
              "Set AUTOGRADER_HIDDEN_SEED or pass --config FILE (or --hidden-seed N).", file=sys.stderr)
    t0 = time.monotonic()
    if a.unsafe_no_sandbox:
        print("warning: --unsafe-no-sandbox: learner code runs with your permissions and can read, change or "
              "delete your files and see the hidden seed. Use it for trusted work only.", file=sys.stderr)
    try:
        rows = grade_batch(a.paths, a.out, a.chapter, a.jobs, seed, limits_with(a.timeout), a.regrade,
                           progress=not a.quiet, images=not a.no_images, isolate=not a.unsafe_no_sandbox)
    except NoSandbox as exc:
        print(f"cannot grade untrusted work here: {exc}.\nThe grader runs learner code only inside its sandbox "
              "(see the README, 'What learner code can do'). To grade work you trust anyway, pass "
              "--unsafe-no-sandbox.", file=sys.stderr)
        return 2
    el = time.monotonic() - t0
    if not rows:
        print(f"no submissions (.ipynb or .py files) found in {' '.join(a.paths)}", file=sys.stderr)
        return 1
    if not a.quiet:
        for r in rows:
            print(f"{r['id']}: {r.get('score', 0):.1f} / {r.get('max_score', 0):.1f}  {r.get('status', '')}")
        print(f"{len(rows)} submission(s) in {el:.1f} s; results in {a.out}/", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
