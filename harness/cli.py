"""Command line: parses arguments and delegates; nothing else lives here."""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from .core.errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, CaseError, HarnessError


def _checked(convert, expected: str, ok, rule: str):
    """An argparse type: convert the text, then ok(value), else one line saying what it must be."""
    def parse(s: str):
        try:
            v = convert(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {s!r}") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"must be {rule}, got {v}")
        return v
    return parse


_positive_int = _checked(int, "a whole number", lambda v: v > 0, "positive")
_seed = _checked(lambda s: int(s, 0), "an integer seed", lambda v: 0 <= v < 2 ** 64, "in [0, 2^64)")
_alpha = _checked(float, "a number", lambda v: 0 < v < 1, "in (0, 1)")
_seconds = _checked(float, "a number of seconds", lambda v: v > 0, "positive")
_number = _checked(float, "a number", math.isfinite, "finite")
_variance = _checked(float, "a number", lambda v: v >= 0, ">= 0 (or inf)")


SAMPLES_HELP = """\
Test values produced anywhere (your renderer, your NumPy code) with the checks of a case:
  finite    any NaN or Inf fails (they are counted and left out of the moments);
  bias      Student's t on 64 batch means of consecutive values against --mean, with the
            detectable bias (80 % power at the Holm/Bonferroni level);
  variance  the sample variance against --variance (an interval on log s² that uses the
            sample kurtosis), guarded by a Hill tail estimate and VOV: a tail too heavy to
            verify fails as unverifiable; --variance inf tests for a heavy tail instead and
            refers the bias test to stable batch means.
Holm over the p-valued checks at --alpha gives the verdict. The values must be independent
draws (batch means of consecutive values must be, for the bias test). At least 1024 finite
values. FILE: a 1-D .npy array (any real dtype; float32 sets the rounding resolution of float)
or text with one number per line (blank lines and # comments skipped). Exit 0 pass, 1 fail,
2 bad input (the file, its shape, too few values)."""


IMAGES_HELP = """\
Test whether TEST and REFERENCE estimate the same image, block by block and as a whole:
Welch's test of block means (Student's t with Welch-Satterthwaite degrees of freedom when a
variance comes from a stack of few renders), Holm over blocks and channels for the verdict,
Benjamini-Hochberg for the map of where they differ. Writes DIR/index.html, p-value and z maps
(EXR, PNG), the difference, CIEDE2000 colour differences, and summary.json.

Each of TEST and REFERENCE is read with OpenImageIO (EXR, HDR, TIFF, PFM, ...) as:
  one file with R, G, B and variance.R, variance.G, variance.B   (mean and squared standard
      error: `render --exr` writes this), or R, G, B with --test-variance FILE;
  one file of sums: sum.R/G/B, sum2.R/G/B (sums of samples and of their squares), optional
      sum3.R/G/B (cubes), and a `count` channel or an integer `spp` attribute;
  several files (a folder, a quoted glob, or a comma list): independent renders of the same
      scene; the variances come from the stack (a renderer whose filter spreads a sample over
      several pixels is allowed for);
  one file with R, G, B only: as REFERENCE, taken as exact (a one-sample test); as TEST, refused.
An `spp` attribute, where present, sizes the blocks. Exit 0 same, 1 differ, 2 bad input."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # bad arguments are bad input: exit code 2, one line
        self.print_usage(sys.stderr)
        print(f"mc-harness: error: {message}", file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)


def parser() -> argparse.ArgumentParser:
    from .estimators.run import DEFAULT_SEED
    from .pipeline import DEFAULT_ALPHA
    p = _Parser(prog="mc-harness", description="Statistical tests of Monte Carlo estimators on OpenCL.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="run suites or case files and decide pass/fail")
    r.add_argument("targets", nargs="+", metavar="TARGET", help="a built-in suite name or a case file (.toml)")
    r.add_argument("--trials", type=_positive_int, help="trials per case (default: enough to detect a 0.5%% bias)")
    r.add_argument("--seed", type=_seed, default=DEFAULT_SEED, help=f"RNG seed (default {DEFAULT_SEED})")
    r.add_argument("--alpha", type=_alpha, default=DEFAULT_ALPHA,
                   help=f"family-wise false-alarm rate of the run (default {DEFAULT_ALPHA})")
    r.add_argument("--json", type=Path, metavar="FILE", help="write the JSON result here (-: to stdout, "
                   "the summary to stderr, no progress bar)")
    r.add_argument("--html", type=Path, metavar="FILE", help="write the HTML report here")
    _executor_arguments(r, "the cases' batches")
    r.add_argument("--junit", type=Path, metavar="FILE",
                   help="write JUnit XML here (one testcase per case; with $GITHUB_STEP_SUMMARY set, "
                        "a Markdown summary is appended there too)")
    r.add_argument("--sequential", action="store_true",
                   help="run each integral and walk case in growing batches and stop when its always-valid "
                        "bias test decides (within 4x the fixed-n trials)")
    cs = sub.add_parser("check-samples", help="test values made anywhere (.npy or one number per line) "
                        "against a mean (and variance): exit 0 pass, 1 fail, 2 bad input",
                        formatter_class=argparse.RawDescriptionHelpFormatter, description=SAMPLES_HELP)
    cs.add_argument("file", type=Path, metavar="FILE", help="a 1-D .npy array, or text with one number per line")
    cs.add_argument("--mean", type=_number, required=True, help="the mean the values should have")
    cs.add_argument("--variance", type=_variance, help="the variance of one value, if known (or inf)")
    cs.add_argument("--alpha", type=_alpha, default=DEFAULT_ALPHA,
                    help=f"family-wise false-alarm rate over the checks (default {DEFAULT_ALPHA})")
    cs.add_argument("--id", default=None, help="the case id in the outputs (default: the file's stem)")
    cs.add_argument("--json", type=Path, metavar="FILE", help="write the JSON result here (as run --json)")
    cs.add_argument("--html", type=Path, metavar="FILE", help="write the HTML report here")
    cs.add_argument("--junit", type=Path, metavar="FILE", help="write JUnit XML here")
    rp = sub.add_parser("report", help="render the HTML report of a saved JSON result")
    rp.add_argument("result", type=Path, metavar="RESULT.json", help="a result written by run --json")
    rp.add_argument("-o", "--output", type=Path, metavar="FILE", help="the HTML file (default: RESULT.html)")
    cp = sub.add_parser("compare", help="what changed between two saved results (exit 1 if a case flipped to fail)")
    cp.add_argument("before", type=Path, metavar="A.json")
    cp.add_argument("after", type=Path, metavar="B.json")
    ca = sub.add_parser("calibrate", help="false-alarm rates of every check over many seeds")
    ca.add_argument("targets", nargs="+", metavar="SUITE", help="built-in suites or case files")
    ca.add_argument("--seeds", type=_positive_int, default=50, help="seeds 1..K (default 50)")
    ca.add_argument("--trials", type=_positive_int, help="trials per case (default: as in run)")
    ca.add_argument("--alpha", type=_alpha, default=DEFAULT_ALPHA, help=f"nominal α (default {DEFAULT_ALPHA})")
    ca.add_argument("--power", action="store_true",
                    help="also measure detection rates of slightly biased estimators against trials")
    ca.add_argument("--json", type=Path, metavar="FILE", help="write the numbers here")
    ca.add_argument("--html", type=Path, metavar="FILE", help="write the calibration report (and power curves) here")
    _executor_arguments(ca, "each seed's cases")
    sub.add_parser("list", help="list built-in suites and their cases")
    sub.add_parser("scenes", help="list built-in scenes, their features and the methods that can see them")
    rd = sub.add_parser("render", help="render a scene to EXR (means and their variances), PNG and JSON")
    rd.add_argument("scene", metavar="SCENE", help="a built-in scene name or a scene file (.toml, or Mitsuba 3 .xml)")
    rd.add_argument("--method", choices=("path", "path_nee", "light", "bdpt"), default="path_nee")
    rd.add_argument("--mis", choices=("none", "balance", "power"), default="power",
                    help="how path_nee and bdpt weigh their strategies (default power)")
    rd.add_argument("--spp", type=_positive_int, default=64, help="samples per pixel (default 64)")
    rd.add_argument("--seed", type=_seed, default=DEFAULT_SEED, help=f"RNG seed (default {DEFAULT_SEED})")
    rd.add_argument("--max-depth", type=int, default=-1,
                    help="longest path in segments (default -1: unbounded, Russian roulette ending the paths)")
    rd.add_argument("--generic", action="store_true", help="the kernel with every feature on (for comparison)")
    rd.add_argument("--exr", type=Path, metavar="FILE", help="write R, G, B and variance.R/G/B here")
    rd.add_argument("--png", type=Path, metavar="FILE", help="write a tone-mapped sRGB PNG here")
    rd.add_argument("--json", type=Path, metavar="FILE", help="write the numbers here")
    _executor_arguments(rd, "the render's ranges of samples (the same bytes as in-process; a reference "
                            "at 32768 spp: --spp 32768 --scheduler ADDRESS)")
    tr = sub.add_parser("truth", help="a scene's derived per-pixel truth as an EXR (an exact reference for `images`)")
    tr.add_argument("scene", metavar="SCENE", help="a built-in scene name or a scene file (.toml)")
    tr.add_argument("--max-depth", type=int, default=-1, help="paths of at most this many segments (default -1: all)")
    tr.add_argument("--exr", type=Path, metavar="FILE", required=True,
                    help="write R, G, B (the truth) and error.R/G/B (its estimated absolute error) here")
    tr.add_argument("--png", type=Path, metavar="FILE", help="write a tone-mapped sRGB PNG here")
    ex = sub.add_parser("export", help="a scene as Mitsuba 3's XML scene file (meshes beside it as PLY)")
    ex.add_argument("scene", metavar="SCENE", help="a built-in scene name or a scene file (.toml)")
    ex.add_argument("--mitsuba", type=Path, metavar="FILE", required=True, help="the .xml to write")
    ex.add_argument("--spp", type=_positive_int, default=64, help="the sampler's sample_count (default 64)")
    ex.add_argument("--max-depth", type=int, default=-1, help="the path integrator's max_depth (default -1)")
    ip = sub.add_parser("import-mitsuba", help="a Mitsuba 3 XML scene file as our scene TOML (render and run "
                        "also take the .xml directly)")
    ip.add_argument("xml", type=Path, metavar="SCENE.xml", help="the Mitsuba 3 XML scene file")
    ip.add_argument("-o", "--output", type=Path, metavar="FILE", required=True, help="the .toml to write")
    ip.add_argument("-D", dest="define", action="append", default=[], metavar="NAME=VALUE",
                    help="set a $parameter, as mitsuba -D does (beats the file's <default>)")
    im = sub.add_parser("images", help="do two renders (any renderer) estimate the same image? (exit 1 if not)",
                        formatter_class=argparse.RawDescriptionHelpFormatter, description=IMAGES_HELP)
    im.add_argument("test", metavar="TEST", help="a file, a folder, a quoted glob pattern, or a comma list of these")
    im.add_argument("reference", metavar="REFERENCE", help="as TEST; one file without variances is taken as exact")
    im.add_argument("--test-variance", type=Path, metavar="FILE",
                    help="squared standard errors of a one-file TEST (its R, G, B or variance.R/G/B)")
    im.add_argument("--reference-variance", type=Path, metavar="FILE", help="the same for REFERENCE")
    im.add_argument("--alpha", type=_alpha, default=0.01,
                    help="family-wise false-alarm rate of the verdict (default 0.01)")
    im.add_argument("--fdr", type=_alpha, help="false-discovery rate of the map of differing blocks (default: alpha)")
    im.add_argument("--block", type=_positive_int, metavar="SIDE",
                    help="block side in pixels (default: the smallest at which block means are near-normal)")
    im.add_argument("--out", type=Path, metavar="DIR", default=Path("images-report"),
                    help="where the page, maps and summary.json go (default images-report/)")
    b = sub.add_parser("bench", help="throughput of the kernels against NumPy, in one run")
    b.add_argument("--quick", action="store_true", help="a short smoke run")
    b.add_argument("--json", type=Path, metavar="FILE", help="write the numbers here")
    b.add_argument("--html", type=Path, metavar="FILE", help="write the benchmark report here")
    return p


STDOUT = Path("-")                  # run --json -: the JSON on stdout
OUTPUTS = {"json": "--json", "html": "--html", "junit": "--junit", "output": "--output", "exr": "--exr",
           "png": "--png", "mitsuba": "--mitsuba"}              # the file outputs; images' --out is a directory


def check_outputs(args: argparse.Namespace) -> None:
    """Every output path writable, before any work: a render or run is not lost at its end to a
    path that cannot be written."""
    for attr, flag in [*OUTPUTS.items(), ("out", "--out")]:
        path = getattr(args, attr, None)
        if path is None or (attr == "json" and path == STDOUT and args.command in ("run", "check-samples")):
            continue
        is_dir = attr == "out"
        if path.exists() and path.is_dir() != is_dir:
            raise CaseError(f"{flag} {path}", f"is a {'file' if is_dir else 'directory'}",
                            f"give {'a directory' if is_dir else 'a file name'}")
        parent = path if is_dir else path.parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        if not parent.is_dir():
            raise CaseError(f"{flag} {path}", f"cannot be written: {parent} is a file, not a directory",
                            "choose another path")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise CaseError(f"{flag} {path}", f"cannot be written: no permission to write in {parent}",
                            "choose another path")


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        check_outputs(args)
        if args.command == "run":
            return _run(args, argv)
        if args.command == "report":
            return _report(args)
        if args.command == "compare":
            return _compare(args)
        if args.command == "calibrate":
            return _calibrate(args)
        if args.command == "list":
            return _list()
        if args.command == "scenes":
            return _scenes()
        if args.command == "render":
            return _render(args)
        if args.command == "export":
            from .transport.mitsuba_xml import export
            from .transport.scene_files import resolve_scene
            export(resolve_scene(args.scene), args.mitsuba, args.spp, args.max_depth)
            print(f"{args.scene}: {args.mitsuba} (Mitsuba 3 XML: mitsuba {args.mitsuba}, or mi.load_file)")
            return 0
        if args.command == "import-mitsuba":
            from .transport.scene_toml import import_mitsuba
            sc = import_mitsuba(args.xml, args.output, args.define)
            print(f"{args.xml}: {args.output} ({len(sc.shapes)} shapes, {len(sc.point_lights)} point lights; "
                  f"python -m harness render {args.output})")
            return 0
        if args.command == "truth":
            from .transport.render import write_truth
            t = write_truth(args.scene, args.exr, args.png, args.max_depth)
            print(f"{args.scene}: {t.source}: {t.formula}; estimated error ≤ {float(t.error.max()):.3g}")
            return 0
        if args.command == "check-samples":
            return _check_samples(args, argv)
        if args.command == "images":
            return _images(args, argv)
        if args.command == "bench":
            from .bench import main as bench_main
            return bench_main(quick=args.quick, json_path=args.json, html_path=args.html)
    except HarnessError as e:
        print(f"mc-harness: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("mc-harness: interrupted; nothing was written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as e:          # a file that failed after all (a full disk): one line, not a traceback
        print(f"mc-harness: {e.filename or 'a file'}: {e.strerror or e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


def _run(args: argparse.Namespace, argv: list[str] | None) -> int:
    from . import session
    from reports.summary import summary_text
    from .progress import bar
    command = ["python", "-m", "harness", *(argv if argv is not None else sys.argv[1:])]
    from .executors import make
    executor = make(args.workers, args.scheduler, args.case_timeout)
    if args.case_timeout is not None and not (args.workers or args.scheduler):
        print(f"mc-harness: --case-timeout {args.case_timeout:g} without --workers: the cases run in 1 worker "
              "process, so that one whose kernel hangs can be ended", file=sys.stderr)
    with bar("run", "case", json_path=args.json) as progress:
        result = session.run(args.targets, trials=args.trials, seed=args.seed, alpha=args.alpha,
                             progress=progress or None, command=command, executor=executor,
                             sequential=args.sequential)
    _write_outputs(result, args)
    print(summary_text(result), file=sys.stderr if args.json == STDOUT else sys.stdout)
    return 1 if result["summary"]["failed"] else 0


def _write_outputs(result: dict, args: argparse.Namespace) -> None:
    """--json, --html, --junit (each atomic), and the GitHub step summary when
    $GITHUB_STEP_SUMMARY is set (a failure to append it is a warning, not a verdict)."""
    import os
    from .core.atomic import write_atomic
    from .core.jsonio import dumps
    if args.json == STDOUT:
        sys.stdout.write(dumps(result))           # for a program reading it: the summary goes to stderr
    elif args.json:
        write_atomic(args.json, dumps(result))
    if args.html:
        from reports.render import write_report
        write_report(args.html, result)
    if getattr(args, "junit", None):
        from reports.junit import junit_xml
        write_atomic(args.junit, junit_xml(result))
    if os.environ.get("GITHUB_STEP_SUMMARY"):
        from reports import step_summary
        try:
            step_summary.append(result)
        except OSError as e:
            print(f"mc-harness: warning: could not append to $GITHUB_STEP_SUMMARY ({e})", file=sys.stderr)


def _check_samples(args: argparse.Namespace, argv: list[str] | None) -> int:
    from .ci import samples
    from reports.summary import summary_text
    values = samples.load_values(args.file)
    command = ["python", "-m", "harness", *(argv if argv is not None else sys.argv[1:])]
    v = samples.examine_values(values, args.mean, args.variance, alpha=args.alpha,
                               case_id=args.id or args.file.stem, where=str(args.file))
    result = samples.values_result(v, alpha=args.alpha, command=command, target=str(args.file))
    _write_outputs(result, args)
    print(summary_text(result), file=sys.stderr if args.json == STDOUT else sys.stdout)
    return 1 if result["summary"]["failed"] else 0


def _calibrate(args: argparse.Namespace) -> int:
    import json
    from . import calibrate
    from .core.atomic import write_atomic
    from .progress import bar
    from .executors import make
    executor = make(args.workers, args.scheduler, args.case_timeout)
    # calibrate announces each seed, power each point of its curves: the bars count those
    with bar("calibrate", "step", args.seeds) as progress:
        cal = calibrate.calibrate(args.targets, args.seeds, trials=args.trials, alpha=args.alpha,
                                  progress=progress or None, executor=executor)
    print(calibrate.summary(cal))
    if args.power:
        with bar("power", "step", len(calibrate.POWER_BIASES) * len(calibrate.POWER_TRIALS)) as progress:
            cal["power"] = calibrate.power(alpha=args.alpha, progress=progress or None)
        print(calibrate.power_summary(cal["power"]))
    if args.json:
        write_atomic(args.json, json.dumps(cal, indent=1) + "\n")
    if args.html:
        from reports.calibration import render_calibration
        write_atomic(args.html, render_calibration(cal))
    return 1 if cal["significant_excess"] else 0


def _report(args: argparse.Namespace) -> int:
    from reports.compare import load_result
    from reports.render import write_report
    out = args.output or args.result.with_suffix(".html")
    write_report(out, load_result(args.result))
    print(out)
    return 0


def _compare(args: argparse.Namespace) -> int:
    from reports.compare import compare, load_result
    c = compare(load_result(args.before), load_result(args.after), str(args.before), str(args.after))
    print(c.text())
    return c.exit_code


def _images(args: argparse.Namespace, argv: list[str] | None) -> int:
    from .images.command import run_images
    command = ["python", "-m", "harness", *(argv if argv is not None else sys.argv[1:])]
    code, line = run_images(args.test, args.reference, test_variance=args.test_variance,
                            reference_variance=args.reference_variance, alpha=args.alpha, fdr=args.fdr,
                            block=args.block, out=args.out, command=command)
    print(line)
    return code


def _list() -> int:
    from .case_files import builtin_suites, load
    for name, path in builtin_suites().items():
        suite = load(path, name=name)
        print(f"{name}: {suite.description}")
        for c in suite.cases:
            print(f"  {c.id:32s} {c.estimator:16s} {c.description}")
    return 0


def _scenes() -> int:
    from .transport.scene_files import builtin_scenes, load_scene
    for name, path in builtin_scenes().items():
        sc = load_scene(path, name=name)
        print(f"{name}: {sc.camera.width}x{sc.camera.height}, features {', '.join(sc.features())}; "
              f"methods {', '.join(sc.methods())}\n  {sc.description}")
    return 0


def _executor_arguments(p: argparse.ArgumentParser, what: str) -> None:
    """--workers, --scheduler, --case-timeout: the same for run, render and calibrate (harness/executors.py)."""
    p.add_argument("--workers", type=_positive_int, metavar="N",
                   help=f"run {what} in N local worker processes (default: in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run them on a Dask distributed cluster (tcp://host:8786; needs mc-harness[dask])")
    p.add_argument("--case-timeout", type=_seconds, metavar="SECONDS",
                   help="fail a case whose work has not returned after SECONDS and go on (default 900 with "
                        "--workers or --scheduler, none in-process; alone, it runs 1 worker process to enforce it)")


def _render(args: argparse.Namespace) -> int:
    from .transport.render import render
    from .progress import bar
    from .executors import InProcess, make
    executor = make(args.workers, args.scheduler, args.case_timeout)
    with bar("render", "path") as progress:
        out = render(args.scene, method=args.method, mis=args.mis, spp=args.spp, seed=args.seed,
                     max_depth=args.max_depth, exr=args.exr, png=args.png, json_path=args.json,
                     generic=args.generic, progress=progress or None,
                     executor=None if isinstance(executor, InProcess) else executor)
    print(f"{out['scene']}: {out['width']}x{out['height']} at {out['spp']} spp, {out['method']}"
          f" ({out['mis']}), {out['seconds']:.2f} s, {out['paths_per_second'] / 1e6:.2f} M paths/s; mean "
          + " ".join(f"{x:.6g}" for x in out["image_mean"]))
    return 0
