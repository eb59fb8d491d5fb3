"""The docs: the site builds with no warning, every entry-point command they show composes, results are rendered
from the benchmark records."""

from __future__ import annotations

import importlib.util
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest
from helpers import ROOT
from hydra.core.override_parser.overrides_parser import OverridesParser
from test_configs import NO_SCHEMA_YET, SWEEPS, _compose

from arma.config import check_config

ENTRY_POINTS = ("train", "evaluate", "generate", "prepare", "pipeline", "tables")
COMMAND = re.compile(rf"^(?:[A-Z_]+=\S+ )*python ({'|'.join(ENTRY_POINTS)})\.py(?: |$)")
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
README_MAX_LINES = 250


def _module(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(path.stem.lstrip("_"), path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


record = _module(ROOT / "benchmarks" / "_record.py")
render = _module(ROOT / "scripts" / "render_results.py")
cards = _module(ROOT / "scripts" / "render_cards.py")


def commands(path: Path) -> list[tuple[int, str]]:
    """(line number, command) of every entry-point command in the file's ```bash blocks; continuations joined."""
    found, in_bash, pending, start = [], False, "", 0
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if line.startswith("```"):
            in_bash = line.strip() == "```bash" and not in_bash
            continue
        if not in_bash:
            continue
        if not pending:
            start = number
        pending += line.rstrip("\\").strip() + " "
        if line.endswith("\\"):
            continue
        if COMMAND.match(pending.strip()):
            found.append((start, pending.strip()))
        pending = ""
    return found


CASES = [(path, number, command) for path in PAGES for number, command in commands(path)]


def test_the_docs_show_commands_of_every_entry_point() -> None:
    shown = {COMMAND.match(c).group(1) for _, _, c in CASES}  # type: ignore[union-attr]
    assert shown == set(ENTRY_POINTS)


@pytest.mark.parametrize(("path", "number", "command"), CASES,
                         ids=[f"{p.relative_to(ROOT)}:{n}" for p, n, _ in CASES])
def test_command_composes(path: Path, number: int, command: str, tmp_path: Path) -> None:
    """The command's overrides compose with Hydra (a sweep: its first value) and pass the entry point's schema."""
    words = shlex.split(command, comments=True)
    words = words[words.index("python") + 1:]
    app, args = words[0].removesuffix(".py"), words[1:]
    try:
        cfg = _compose(app, tmp_path, *_overrides(args, f"{path.name}:{number}"))
        if app not in NO_SCHEMA_YET:
            check_config(cfg, app)
    except Exception as err:  # noqa: BLE001 - reported with the file and line that shows the command
        pytest.fail(f"{path.relative_to(ROOT)}:{number}: `{command}` does not compose: {type(err).__name__}: {err}")


def _overrides(args: list[str], where: str) -> list[str]:
    """The Hydra overrides of a command's arguments: ``-m`` dropped, ``--config-dir sweeps`` as a search path, a
    sweep by its first value."""
    overrides: list[str] = []
    while args:
        word = args.pop(0)
        if word in ("-m", "--multirun"):
            continue
        if word == "--config-dir":
            assert Path(args.pop(0)) == Path("sweeps"), f"{where}: only sweeps/ is a config dir"
            overrides.append(f"hydra.searchpath=[file://{SWEEPS}]")
            continue
        assert not word.startswith("-"), f"{where}: {word!r} is not composed by this test"
        override = OverridesParser.create().parse_overrides([word])[0]
        overrides.append(f"{override.get_key_element()}={next(override.sweep_string_iterator())}"
                         if override.is_sweep_override() else word)
    return overrides


def test_readme_is_short_and_undated() -> None:
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= README_MAX_LINES
    assert not re.search(r"\b20\d\d-\d\d-\d\d\b", text), "the README names a date"
    assert "make demo" in text and "make test" in text and "docs/images/rollouts.png" in text


@pytest.mark.slow
def test_site_builds_strictly(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (tmp_path / "site" / "architecture" / "index.html").is_file()


def _info(kind: str) -> dict[str, object]:
    return {"kind": kind, "cpu": "AMD EPYC", "flags": ["avx2"], "cores": 2, "torch": "2.13.0"}


def test_a_record_replaces_its_predecessor_per_machine_kind(tmp_path: Path) -> None:
    record.write_record("rollout_cache", {"cached (s)": 30.0}, tmp_path, _info("2cpu-avx2"))
    path = record.write_record("rollout_cache", {"cached (s)": 22.5, "speed-up": 59.5}, tmp_path, _info("2cpu-avx2"))
    record.write_record("rollout_cache", {"cached (s)": 5.6, "speed-up": 4.75}, tmp_path, _info("2cpu-avx512bf16"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rollout_cache-2cpu-avx2.json",
                                                            "rollout_cache-2cpu-avx512bf16.json"]
    saved = json.loads(path.read_text())
    assert saved["figures"] == {"cached (s)": 22.5, "speed-up": 59.5} and saved["machine"]["cpu"] == "AMD EPYC"
    assert re.fullmatch(r"[0-9a-f]{12}(-dirty)?", saved["commit"]) and re.fullmatch(r"\d{4}-\d\d-\d\d", saved["date"])
    assert record.machine()["torch"] and record.machine()["cores"] >= 1


def test_results_are_rendered_from_the_records(tmp_path: Path) -> None:
    results = tmp_path / "results"
    record.write_record("rollout_cache", {"cached (s)": 22.51, "speed-up": 59.5}, results, _info("2cpu-avx2"))
    record.write_record("rollout_cache", {"cached (s)": 5.6}, results, _info("2cpu-avx512bf16"))
    readme, page = tmp_path / "README.md", tmp_path / "results.md"
    readme.write_text(f"# x\n\nbefore\n{render.START}\nold\n{render.END}\nafter\n")
    args = ["--results", str(results), "--page", str(page), "--readme", str(readme)]
    assert render.main([*args, "--check"]) == 1
    assert render.main(args) == 0 and render.main([*args, "--check"]) == 0
    text = page.read_text()
    assert "| figure | 2cpu-avx2 | 2cpu-avx512bf16 |" in text
    assert "| cached (s) | 22.51 | 5.6 |" in text and "| speed-up | 59.5 | – |" in text
    assert "| 2cpu-avx2 | AMD EPYC (2 cores; avx2; torch 2.13.0) |" in text
    assert "`token_ceiling`" in text.split("## Not recorded yet")[1]
    table = readme.read_text()
    assert table.startswith("# x\n\nbefore\n") and table.endswith(f"{render.END}\nafter\n") and "old" not in table
    assert "| rollout_cache | 2cpu-avx2 | cached (s) 22.51; speed-up 59.5 |" in table
    assert "| token_ceiling | – | no record yet |" in table


def test_committed_results_are_up_to_date() -> None:
    assert render.main(["--check"]) == 0, "run python scripts/render_results.py"


def test_committed_model_cards_page_is_up_to_date(tmp_path: Path) -> None:
    assert cards.main(["--check"]) == 0, "run python scripts/render_cards.py"
    resume = tmp_path / "release" / "resume"
    resume.mkdir(parents=True)
    (resume / "meta.json").write_text(json.dumps({"name": "meta", "step": 300, "fit_seconds": 7200.0,
                                                  "val": [{"step": 249, "val/loss": 1.5}]}))
    page = tmp_path / "models.md"
    assert cards.main(["--release", str(tmp_path / "release"), "--page", str(page), "--check"]) == 1
    cards.main(["--release", str(tmp_path / "release"), "--page", str(page)])
    text = page.read_text()
    assert "No model is released yet." in text and "| meta | 300 | 2 | val/loss 1.5 (step 249) |" in text
