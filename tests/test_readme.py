"""The README's runnable code blocks run, as a reader of a fresh clone would run them.

A block is runnable when the line before its opening fence is ``<!-- runnable -->``; only cheap blocks are. Python
blocks run as scripts, shell blocks line by line (``eos-pomdp …`` as ``python -m eos_pomdp …``, ``python …`` with
this interpreter), each in a fresh folder that holds the repository's ``examples/`` (so the sample image's relative
paths resolve and outputs land in the folder), with the tests' JAX compilation cache.
"""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
MARKER = "<!-- runnable -->"
FENCE = re.compile(r"^```(\w*)\s*$")


def runnable_blocks(text: str) -> list[tuple[int, str, str]]:
    """(line number of the fence, language, code) of every block whose fence follows the marker line."""
    lines, out = text.splitlines(), []
    for i, line in enumerate(lines):
        if line.strip() != MARKER:
            continue
        opening = FENCE.match(lines[i + 1]) if i + 1 < len(lines) else None
        if opening is None or not opening.group(1):
            raise AssertionError(f"README line {i + 1}: {MARKER} must stand right before a fence with a language")
        end = next(j for j in range(i + 2, len(lines)) if lines[j].startswith("```"))
        out.append((i + 2, opening.group(1), "\n".join(lines[i + 2:end]) + "\n"))
    return out


BLOCKS = runnable_blocks(README.read_text())


def shell_commands(code: str) -> list[list[str]]:
    """The argument lists of a shell block (comments dropped, ``\\`` continuations joined)."""
    commands = []
    for line in code.replace("\\\n", " ").splitlines():
        args = shlex.split(line, comments=True)
        if not args:
            continue
        if args[0] in ("eos-pomdp", ".venv/bin/eos-pomdp"):
            args = [sys.executable, "-m", "eos_pomdp", *args[1:]]
        elif args[0] in ("python", ".venv/bin/python"):
            args = [sys.executable, *args[1:]]
        else:
            raise AssertionError(f"a runnable shell block may run only eos-pomdp or python, got {line!r}")
        commands.append(args)
    return commands


def environment(cache: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
               PYOPENGL_PLATFORM=os.environ.get("PYOPENGL_PLATFORM", "egl"),
               JAX_PLATFORMS=os.environ.get("JAX_PLATFORMS", "cpu"),
               JAX_COMPILATION_CACHE_DIR=str(cache), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.1",
               JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
    return env


def run(args: list[str], cwd: Path, env: dict) -> subprocess.CompletedProcess:
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"{shlex.join(args)} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return done


def test_the_readme_marks_the_sample_commands_runnable():
    languages = [lang for _, lang, _ in BLOCKS]
    assert "python" in languages and "bash" in languages
    assert all(lang in ("python", "bash") for lang in languages)
    assert any("examples/data" in code for _, _, code in BLOCKS)


def test_shell_blocks_run_only_the_package(tmp_path):
    assert shell_commands("eos-pomdp a --b 'c d'  # note\n\n.venv/bin/python x.py \\\n  --y 1\n") == [
        [sys.executable, "-m", "eos_pomdp", "a", "--b", "c d"], [sys.executable, "x.py", "--y", "1"]]
    with pytest.raises(AssertionError, match="only eos-pomdp or python"):
        shell_commands("rm -rf out\n")
    with pytest.raises(AssertionError, match="must stand right before a fence"):
        runnable_blocks(f"{MARKER}\ntext\n```python\n```\n")


def test_the_files_the_readme_names_are_in_the_repository():
    text = README.read_text()
    links = re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", text)  # relative markdown links
    paths = re.findall(r"\b((?:examples|docs)/[\w./-]+\.\w+)", text)  # files named in the text and the code
    assert links and paths
    missing = sorted({p for p in links + paths if not (ROOT / p).exists()})
    assert not missing, f"the README names files a clone does not have: {missing}"


@pytest.mark.parametrize("line, language, code", BLOCKS, ids=[f"line{n}-{lang}" for n, lang, _ in BLOCKS])
def test_runnable_block(line, language, code, tmp_path):
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    env = environment(Path(os.environ.get("EOS_POMDP_JAX_CACHE", ROOT / ".jax_cache")))
    if language == "python":
        (tmp_path / "block.py").write_text(code)
        run([sys.executable, "block.py"], tmp_path, env)
    else:
        for args in shell_commands(code):
            run(args, tmp_path, env)
