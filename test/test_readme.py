"""The README is code: every shell example marked runnable in README.md and docs/*.md runs as
written, from a fresh build, and exits 0.

Marking a block
    Put the line ``<!-- runnable -->`` (optionally with options, below) directly before a
    fenced block (```` ``` ````, ```` ```bash ````, ```` ```sh ````). Only marked blocks run;
    mark one only if it runs as written in well under a minute.

How a block runs
    ``bash -e -o pipefail`` runs the whole block in a temporary workspace: one per Markdown
    file, shared by that file's blocks, which run in document order (as a reader follows
    them: a ``train`` block leaves ``models/`` for the ``plot`` block after it). The
    workspace has ``bags/`` (a link to the sample bags) and nothing else. ``ros2 run PKG EXE
    ARGS`` runs the installed file ``install/PKG/lib/PKG/EXE ARGS`` through a small ``ros2``
    shim first on ``PATH`` (``ros2 launch`` is refused: launch is not among the wheels).
    Every block gets its own ROS_DOMAIN_ID and localhost-only discovery.

Options (``<!-- runnable: with=roomba_sim/strategy timeout=5 -->``)
    ``with=PKG/EXE[@NS],...``  start these nodes (``ros2 run PKG EXE``, default parameters,
        under namespace NS if given) in the background before the block, so an example that
        needs a running graph has one (e.g. ``with=roomba_sim/sim,roomba_sim/strategy`` for
        a recogniser); they are stopped with SIGINT afterwards.
    ``timeout=N``  every ``ros2 run`` of the block that is still running after N seconds
        (a node that runs until stopped) gets SIGINT and must then exit 0, as the README
        promises for every node.
    ``limit=N``  the whole block must finish within N seconds (default 120).

See docs/architecture.md ("The README is code").
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from conftest import INSTALL, ROOT

DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
DIRECTIVE = re.compile(r"^<!--\s*runnable(?::\s*(?P<options>.*?))?\s*-->\s*$")
FENCE = re.compile(r"^(?P<fence>```+)\s*(?P<lang>[\w-]*)\s*$")
SHELLS = {"", "bash", "sh", "shell", "console"}
SHIM = """#!/usr/bin/env bash
# ros2 shim of the README test: `ros2 run PKG EXE ARGS...` -> the installed EXE
if [ "$1" != run ] || [ $# -lt 3 ]; then
  echo "ros2 shim (test/test_readme.py): only 'ros2 run PKG EXE ...' is available" >&2
  exit 127
fi
exe="$LFO_INSTALL/$2/lib/$2/$3"
[ -x "$exe" ] || exe="$LFO_INSTALL/lib/$2/$3"
shift 3
if [ -n "$LFO_RUN_TIMEOUT" ]; then
  exec timeout --preserve-status --kill-after=20 -s INT "$LFO_RUN_TIMEOUT" "$exe" "$@"
fi
exec "$exe" "$@"
"""


@dataclass
class Block:
    document: Path
    line: int                    # 1-based line of the opening fence
    code: str
    options: dict[str, str] = field(default_factory=dict)

    @property
    def id(self) -> str:
        return f"{self.document.relative_to(ROOT)}:{self.line}"


def parse_options(text: str | None, where: str) -> dict[str, str]:
    options = {}
    for token in shlex.split(text or ""):
        key, sep, value = token.partition("=")
        if not sep or key not in ("with", "timeout", "limit"):
            raise ValueError(f"{where}: unknown runnable option {token!r}")
        options[key] = value
    return options


def runnable_blocks(document: Path) -> list[Block]:
    """The fenced shell blocks of ``document`` marked ``<!-- runnable ... -->``."""
    lines = document.read_text(encoding="utf-8").splitlines()
    blocks, i = [], 0
    while i < len(lines):
        match = DIRECTIVE.match(lines[i].strip())
        if not match:
            i += 1
            continue
        where = f"{document.name}:{i + 1}"
        options = parse_options(match.group("options"), where)
        j = i + 1
        while j < len(lines) and not lines[j].strip():
            j += 1
        fence = FENCE.match(lines[j].strip()) if j < len(lines) else None
        if not fence or fence.group("lang") not in SHELLS:
            raise ValueError(f"{where}: <!-- runnable --> must precede a fenced shell block")
        end = j + 1
        while end < len(lines) and lines[end].strip() != fence.group("fence"):
            end += 1
        if end == len(lines):
            raise ValueError(f"{where}: the fenced block is never closed")
        blocks.append(Block(document, j + 1, "\n".join(lines[j + 1:end]) + "\n", options))
        i = end + 1
    return blocks


BLOCKS = [block for document in DOCUMENTS for block in runnable_blocks(document)]


@pytest.fixture(scope="module")
def workspaces(tmp_path_factory):
    """One workspace per document (blocks of a document share it, in order)."""
    shim_dir = tmp_path_factory.mktemp("shim")
    (shim_dir / "ros2").write_text(SHIM)
    (shim_dir / "ros2").chmod(0o755)
    made: dict[Path, Path] = {}

    def workspace(document: Path) -> Path:
        if document not in made:
            ws = tmp_path_factory.mktemp(document.stem)
            (ws / "bags").symlink_to(ROOT / "bags")
            made[document] = ws
        return made[document]

    workspace.shim_dir = shim_dir  # type: ignore[attr-defined]
    return workspace


def block_env(shim_dir: Path, index: int) -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{shim_dir}{os.pathsep}{ROOT / '.venv' / 'bin'}{os.pathsep}{env['PATH']}"
    env["LFO_INSTALL"] = str(INSTALL)
    env["ROS_DOMAIN_ID"] = str((os.getpid() + 7 * index) % 200 + 10)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env.pop("LFO_RUN_TIMEOUT", None)
    return env


def start_background(spec: str, env: dict[str, str], cwd: Path, log: Path):
    node, _, namespace = spec.partition("@")
    package, _, exe = node.partition("/")
    cmd = ["ros2", "run", package, exe]
    if namespace:
        cmd += ["--ros-args", "-r", f"__ns:={namespace}"]
    return subprocess.Popen(cmd, env=env, cwd=cwd, stdout=log.open("w"),
                            stderr=subprocess.STDOUT, start_new_session=True)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def test_documents_have_runnable_blocks():
    """The harness finds the README's examples (a broken directive would hide them all)."""
    assert sum(b.document.name == "README.md" for b in BLOCKS) >= 5


@pytest.mark.parametrize("block", BLOCKS, ids=[b.id for b in BLOCKS])
def test_runnable_block(block: Block, workspaces, tmp_path):
    ws = workspaces(block.document)
    env = block_env(workspaces.shim_dir, BLOCKS.index(block))
    if "timeout" in block.options:
        env["LFO_RUN_TIMEOUT"] = block.options["timeout"]
    background = [start_background(spec, {**env, "LFO_RUN_TIMEOUT": ""}, ws,
                                   tmp_path / f"with-{i}.log")
                  for i, spec in enumerate(filter(None, block.options.get("with", "")
                                                  .split(",")))]
    try:
        if background:
            time.sleep(2.0)          # let them start; the lockstep sim waits for its driver
        result = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", block.code], cwd=ws,
                                env=env, capture_output=True, text=True,
                                timeout=float(block.options.get("limit", 120)))
    finally:
        for proc in background:
            stop(proc)
    logs = "".join(f"\n--- background {p.read_text()}" for p in tmp_path.glob("with-*.log"))
    assert result.returncode == 0, (
        f"{block.id} exited {result.returncode}\n--- block\n{block.code}--- stdout\n"
        f"{result.stdout[-3000:]}\n--- stderr\n{result.stderr[-3000:]}{logs[-2000:]}")
    assert "Traceback" not in result.stderr, result.stderr[-3000:]


def test_directive_parser_rejects_typos(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text("<!-- runnable: timeuot=3 -->\n```bash\ntrue\n```\n")
    with pytest.raises(ValueError, match="unknown runnable option"):
        runnable_blocks(doc)
    doc.write_text("<!-- runnable -->\n    indented code is not fenced\n")
    with pytest.raises(ValueError, match="must precede a fenced shell block"):
        runnable_blocks(doc)
    doc.write_text("<!-- runnable: with=roomba_sim/sim timeout=4 -->\n\n```sh\nls\n```\n")
    (block,) = runnable_blocks(doc)
    assert block.code == "ls\n" and block.options == {"with": "roomba_sim/sim", "timeout": "4"}
