"""`make mutate`: one-line mutants of camnet's core modules against the tests
that should catch them.

Each mutant in mutants.toml names a file, a snippet that occurs exactly once
in it, its replacement, and the tests that claim to catch the change. For
each, the runner builds an overlay of the package (a tree of symlinks to the
working tree, the mutated file a real file) and runs those tests with the
overlay first on PYTHONPATH, so the working tree is never edited and the
processes the tests start (`camnet up`, agents, the world) import the mutant
too. A mutant is killed when its tests fail (or time out), survives when they
pass. Before any mutant, the union of the named tests runs once on an
unmutated overlay: a test that fails there would kill every mutant falsely.

    .venv/bin/python tests/mutation/run.py [--only ID ...] [--each] [--jobs 2] [--docs]

Writes runs/mutate-<time>/report.md and report.json; --docs also puts the
table into docs/testing.md between its mutation markers. Exit code 1 when a
mutant survives, 2 when the baseline fails.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MUTANTS = Path(__file__).with_name("mutants.toml")
# setup.py's layout: these folders install as camnet.<folder>, configs/ as camnet/configs
FOLDERS = ("agents", "mesh", "runtime", "scenarios", "vehicle_links", "world_sim")
TIMEOUT_S = 600.0  # [s wall] a mutant's tests; one that hangs them counts as killed (a timeout)
DOCS = ROOT / "docs" / "testing.md"
BEGIN, END = "<!-- mutation report: begin -->", "<!-- mutation report: end -->"


@dataclass(frozen=True)
class Mutant:
    id: str
    file: str  # relative to the repository
    old: str
    new: str
    tests: tuple[str, ...]
    why: str

    def mutated(self) -> str:
        text = (ROOT / self.file).read_text()
        if text.count(self.old) != 1:
            raise SystemExit(f"mutants.toml: mutant {self.id}: its `old` occurs {text.count(self.old)} times in "
                             f"{self.file}, not once (the code moved on: mend the mutant)")
        return text.replace(self.old, self.new)


@dataclass
class Result:
    id: str
    file: str
    outcome: str  # killed | survived | timeout | error
    by: list[str]  # the failing tests that killed it
    wall_s: float
    why: str


def load(path: Path = MUTANTS) -> list[Mutant]:
    raw = tomllib.loads(path.read_text())
    mutants = []
    for i, entry in enumerate(raw.get("mutant", [])):
        missing = {"id", "file", "old", "new", "tests", "why"} - set(entry)
        if missing:
            raise SystemExit(f"{path}: mutant #{i + 1} ({entry.get('id', '?')}) lacks {sorted(missing)}")
        mutants.append(Mutant(entry["id"], entry["file"], entry["old"], entry["new"], tuple(entry["tests"]),
                              entry["why"]))
    ids = [m.id for m in mutants]
    if len(set(ids)) != len(ids):
        raise SystemExit(f"{path}: duplicate mutant ids {sorted({i for i in ids if ids.count(i) > 1})}")
    return mutants


def overlay(into: Path, mutant: Mutant | None) -> Path:
    """The package as setup.py lays it out, every file a symlink into the
    working tree but the mutated one; the directory to put on PYTHONPATH."""
    site = into / "site"
    package = site / "camnet"
    sources = [(ROOT / "camnet", package), (ROOT / "configs", package / "configs")]
    sources += [(ROOT / folder, package / folder) for folder in FOLDERS]
    for src, dst in sources:
        for path in src.rglob("*"):
            if "__pycache__" in path.parts or path.is_dir():
                continue
            target = dst / path.relative_to(src)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.symlink_to(path)
    if mutant is not None:
        relative = Path(mutant.file)  # camnet/x.py sits at the package's top, agents/x.py at camnet/agents/x.py
        target = package / (relative.relative_to("camnet") if relative.parts[0] == "camnet" else relative)
        target.unlink()
        target.write_text(mutant.mutated())
    return site


def overlay_env(site: Path) -> dict[str, str]:
    """The environment of a process that imports camnet from the overlay:
    first on PYTHONPATH, and the working directory (the repository, whose
    camnet/ would come first) not put on sys.path (PYTHONSAFEPATH, Python
    3.11+), in the tests' processes and in every process they start."""
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(ROOT / "tests")]), PYTHONSAFEPATH="1",
                HYPOTHESIS_PROFILE="mutate",
                PYTHONDONTWRITEBYTECODE="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")


def pytest(site: Path, tests: tuple[str, ...], *extra: str, timeout_s: float = TIMEOUT_S) -> tuple[int, str]:
    env = overlay_env(site)
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
           "--no-header", "-rf", *extra, *tests]
    try:
        done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as err:
        out = err.stdout.decode() if isinstance(err.stdout, bytes) else (err.stdout or "")
        return -1, out
    return done.returncode, done.stdout + done.stderr


def check_overlay(site: Path) -> None:
    """That a process started with the overlay imports camnet from it, not
    from the editable install."""
    out = subprocess.run([sys.executable, "-c", "import camnet.mesh.selection as m; print(m.__file__)"],
                         cwd=ROOT, env=overlay_env(site), capture_output=True, text=True, check=True).stdout.strip()
    if not out.startswith(str(site)):
        raise SystemExit(f"the overlay is not imported first (camnet.mesh.selection came from {out}): "
                         "the runner cannot test mutants here")


def run_one(mutant: Mutant, scratch: Path, each: bool = False) -> Result:
    """The mutant's tests on its overlay: up to the first failure, or (`each`) all of them."""
    start = time.monotonic()
    with tempfile.TemporaryDirectory(dir=scratch, prefix=f"{mutant.id}-") as tmp:
        site = overlay(Path(tmp), mutant)
        rc, out = pytest(site, mutant.tests, f"--basetemp={Path(tmp) / 'pytest'}", *([] if each else ["-x"]))
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", out, flags=re.M)
    if rc == -1:
        outcome = "timeout"
    elif rc == 0:
        outcome = "survived"
    elif rc == 1 or failed:
        outcome = "killed"
    else:  # pytest itself failed (collection, usage): the mutant was not judged
        outcome = "error"
        failed = [out.strip().splitlines()[-1] if out.strip() else f"pytest exit code {rc}"]
    return Result(mutant.id, mutant.file, outcome, failed, time.monotonic() - start, mutant.why)


def baseline(mutants: list[Mutant], scratch: Path, jobs: int) -> None:
    tests = tuple(dict.fromkeys(t for m in mutants for t in m.tests))
    print(f"baseline: the {len(tests)} named tests on the unmutated package ...", flush=True)
    start = time.monotonic()
    with tempfile.TemporaryDirectory(dir=scratch, prefix="baseline-") as tmp:
        site = overlay(Path(tmp), None)
        check_overlay(site)
        extra = ["-n", str(jobs)] if jobs > 1 else []
        rc, out = pytest(site, tests, f"--basetemp={Path(tmp) / 'pytest'}", *extra, timeout_s=3 * TIMEOUT_S)
    if rc != 0:
        failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", out, flags=re.M)
        tail = "\n".join(out.strip().splitlines()[-15:])
        print(f"baseline failed (exit {rc}): {failed or tail}\nfix those tests first: every mutant would count "
              "as killed", file=sys.stderr)
        raise SystemExit(2)
    print(f"baseline: passed in {time.monotonic() - start:.0f} s", flush=True)


def table(results: list[Result]) -> str:
    counts = {k: sum(r.outcome == k for r in results) for k in ("killed", "timeout", "survived", "error")}
    lines = [f"{len(results)} mutants: {counts['killed']} killed, {counts['timeout']} killed by a timeout, "
             f"{counts['survived']} survived, {counts['error']} not judged (pytest error).", "",
             "| mutant | file | outcome | caught by | what it breaks |", "|---|---|---|---|---|"]
    for r in results:
        by = ", ".join(f"`{t.split('::')[-1]}`" for t in r.by[:2]) + (" ..." if len(r.by) > 2 else "")
        lines.append(f"| `{r.id}` | `{r.file}` | {r.outcome} | {by or '—'} | {r.why.replace('|', '/')} |")
    return "\n".join(lines) + "\n"


def write_docs(report: str) -> None:
    text = DOCS.read_text()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{DOCS} has no {BEGIN} ... {END} section to put the report in")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    DOCS.write_text(f"{head}{BEGIN}\n{report}{END}{tail}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="make mutate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="+", metavar="ID", help="these mutants only")
    parser.add_argument("--jobs", type=int, default=2, help="mutants tested at once (default 2: two cores)")
    parser.add_argument("--docs", action="store_true", help="also write the table into docs/testing.md")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    parser.add_argument("--each", action="store_true",
                        help="run every named test of a mutant, not only up to the first that fails")
    args = parser.parse_args(argv)
    mutants = load()
    if args.only:
        unknown = sorted(set(args.only) - {m.id for m in mutants})
        if unknown:
            parser.error(f"no mutant {unknown}; --list shows them")
        mutants = [m for m in mutants if m.id in args.only]
    for m in mutants:
        m.mutated()  # every snippet still found once, before anything runs
    if args.list:
        for m in mutants:
            print(f"{m.id:36s} {m.file:36s} {m.why}")
        return 0
    folder = ROOT / "runs" / f"mutate-{time.strftime('%Y%m%d-%H%M%S')}"
    folder.mkdir(parents=True)
    scratch = Path(tempfile.mkdtemp(prefix="camnet-mutate-"))
    try:
        baseline(mutants, scratch, args.jobs)
        results: list[Result] = []
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            for i, result in enumerate(pool.map(lambda m: run_one(m, scratch, args.each), mutants), 1):
                results.append(result)
                by = f" by {', '.join(result.by)}" if result.by and result.outcome != "survived" else ""
                print(f"[{i}/{len(mutants)}] {result.id}: {result.outcome}{by} ({result.wall_s:.0f} s)", flush=True)
                (folder / "report.json").write_text(json.dumps([asdict(r) for r in results], indent=2) + "\n")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    report = table(results)
    (folder / "report.md").write_text(f"# Mutation report\n\n{report}")
    print("\n" + report)
    print(f"report: {folder / 'report.md'}")
    if args.docs:
        write_docs(report)
        print(f"written into {DOCS.relative_to(ROOT)}")
    return 1 if any(r.outcome in ("survived", "error") for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
