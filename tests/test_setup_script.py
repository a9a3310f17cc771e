"""The renderer step of scripts/setup.sh decides right on fresh and updated Debian machines.

The step runs for real (``SETUP_ONLY=renderer``) in bash against a temporary /etc (``SETUP_ETC``:
os-release and apt's sources) and shims on PATH for the system tools it drives: ``dpkg-query`` (reports
the installed mesa-vulkan-drivers version, or fails like dpkg-query for a package never installed),
``apt-get`` (records its calls; ``install`` makes dpkg-query report the version apt would install from
the chosen suite, and ``-t SUITE`` fails like apt when no source for SUITE exists), ``id`` (not root)
and ``sudo`` (runs the command). PATH holds nothing else but links to the few standard tools the step
uses, so there is no ``nvidia-smi`` and no real apt.

On the script before the fix (``git show 970b79e:scripts/setup.sh``) the unknown-package cases fail:
``have=$(mesa_version)`` ends setup under ``set -euo pipefail`` before anything is installed. That
script has neither hook, so to check, patch them into its old logic and point the tests at it::

    git show 970b79e:scripts/setup.sh | sed 's#/etc/#${SETUP_ETC:-/etc}/#g; s#^    install_renderer$#&; exit 0#' \\
        > /tmp/setup_old.sh
    GLEAM_SETUP_SCRIPT=/tmp/setup_old.sh python -m pytest tests/test_setup_script.py -q
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = Path(os.environ.get("GLEAM_SETUP_SCRIPT", REPO / "scripts" / "setup.sh"))
MIRROR = "http://mirror.invalid/debian"  # a reserved name: the step must copy it, never name its own

# What `apt-get install mesa-vulkan-drivers` would bring from each suite.
BOOKWORM_MESA, BACKPORTS_MESA, TRIXIE_MESA = "22.3.6-1+deb12u1", "25.0.7-2~bpo12+1", "25.0.7-2"
TOOLS = ("awk", "cat", "dirname", "env", "grep", "head", "sed", "sort", "tee")

SHIMS = {
    "dpkg-query": """#!/bin/sh
if [ -s "$FAKE_STATE/mesa_version" ]; then cat "$FAKE_STATE/mesa_version"; exit 0; fi
echo "dpkg-query: no packages found matching mesa-vulkan-drivers" >&2
exit 1
""",
    "apt-get": """#!/bin/sh
echo "$*" >> "$FAKE_STATE/apt_calls"
case " $* " in *" $FAKE_APT_FAIL "*) echo "E: simulated failure of apt-get $FAKE_APT_FAIL" >&2; exit 100 ;; esac
case " $* " in
    *" -t "*)
        suite=$(echo " $* " | sed 's/.* -t \\([^ ]*\\) .*/\\1/')
        grep -rqs -- "$suite" "$SETUP_ETC/apt" || { echo "E: The value '$suite' is invalid for APT::Default-Release" >&2; exit 100; }
        candidate=$FAKE_BACKPORTS_CANDIDATE ;;
    *) candidate=$FAKE_CANDIDATE ;;
esac
case " $* " in *" install "*) printf '%s' "$candidate" > "$FAKE_STATE/mesa_version" ;; esac
exit 0
""",
    "id": """#!/bin/sh
[ "$1" = "-u" ] && echo 1000
""",
    "sudo": """#!/bin/sh
exec "$@"
""",
}

OS_RELEASE = {
    "bookworm": 'PRETTY_NAME="Debian GNU/Linux 12 (bookworm)"\nNAME="Debian GNU/Linux"\nVERSION_ID="12"\n'
                'VERSION="12 (bookworm)"\nVERSION_CODENAME=bookworm\nID=debian\n',
    "trixie": 'PRETTY_NAME="Debian GNU/Linux 13 (trixie)"\nNAME="Debian GNU/Linux"\nVERSION_ID="13"\n'
              'VERSION="13 (trixie)"\nVERSION_CODENAME=trixie\nID=debian\n',
}


def deb822_sources(codename: str) -> str:
    """Debian's own layout: a main stanza, a security stanza, comments inside stanzas."""
    return (f"Types: deb\n# snapshot of {MIRROR}\nURIs: {MIRROR}\nSuites: {codename} {codename}-updates\n"
            "Components: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n\n"
            f"Types: deb\nURIs: {MIRROR}-security\nSuites: {codename}-security\nComponents: main\n"
            "Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg\n")


def one_line_sources(codename: str) -> str:
    return (f"# {MIRROR} {codename} main (a comment)\n"
            f"deb [arch=amd64 signed-by=/usr/share/keyrings/debian-archive-keyring.gpg] {MIRROR} {codename} main\n"
            f"deb {MIRROR}-security {codename}-security main\n")


@dataclass
class Run:
    returncode: int
    stdout: str
    stderr: str
    apt_calls: list[str]
    etc: Path

    @property
    def installs(self) -> list[str]:
        return [c for c in self.apt_calls if " install " in f" {c} "]

    def backports_source(self) -> Path:
        return self.etc / "apt" / "sources.list.d" / "bookworm-backports.sources"


def run_renderer_step(tmp_path: Path, codename: str, installed: str | None, sources: str = "deb822",
                      extra_env: dict | None = None, more_files: dict[str, str] | None = None) -> Run:
    """Run ``SETUP_ONLY=renderer scripts/setup.sh`` on a fake machine; return what it did."""
    etc, state, bin_dir = tmp_path / "etc", tmp_path / "state", tmp_path / "bin"
    for d in (etc / "apt" / "sources.list.d", state, bin_dir):
        d.mkdir(parents=True)
    for rel, text in (more_files or {}).items():
        (etc / rel).parent.mkdir(parents=True, exist_ok=True)
        (etc / rel).write_text(text)
    (etc / "os-release").write_text(OS_RELEASE[codename])
    if sources == "deb822":
        (etc / "apt" / "sources.list.d" / "debian.sources").write_text(deb822_sources(codename))
    elif sources == "one-line":
        (etc / "apt" / "sources.list").write_text(one_line_sources(codename))
    if installed is not None:
        (state / "mesa_version").write_text(installed)
    for name, text in SHIMS.items():
        (bin_dir / name).write_text(text)
        (bin_dir / name).chmod(0o755)
    for tool in TOOLS:
        (bin_dir / tool).symlink_to(shutil.which(tool))

    env = {"PATH": str(bin_dir), "HOME": str(tmp_path), "SETUP_ONLY": "renderer", "SETUP_ETC": str(etc),
           "FAKE_STATE": str(state), "FAKE_APT_FAIL": "no-such-subcommand",
           "FAKE_CANDIDATE": BOOKWORM_MESA if codename == "bookworm" else TRIXIE_MESA,
           "FAKE_BACKPORTS_CANDIDATE": BACKPORTS_MESA}
    env.update(extra_env or {})
    proc = subprocess.run([shutil.which("bash"), str(SCRIPT)], env=env, capture_output=True, text=True, timeout=60)
    calls_file = state / "apt_calls"
    calls = calls_file.read_text().splitlines() if calls_file.exists() else []
    return Run(proc.returncode, proc.stdout, proc.stderr, calls, etc)


def _assert_ok(run: Run) -> None:
    assert run.returncode == 0, f"setup failed (rc={run.returncode}):\n{run.stdout}\n{run.stderr}"


@pytest.mark.parametrize("sources", ["deb822", "one-line"])
@pytest.mark.parametrize("installed", [None, BOOKWORM_MESA], ids=["not-installed", "mesa-22"])
def test_bookworm_without_new_mesa_installs_from_backports(tmp_path, installed, sources):
    run = run_renderer_step(tmp_path, "bookworm", installed, sources)
    _assert_ok(run)
    src = run.backports_source()
    assert src.read_text() == (f"Types: deb\nURIs: {MIRROR}\nSuites: bookworm-backports\nComponents: main\n"
                               "Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg\n")
    assert run.apt_calls[0].split()[0] == "update"
    assert len(run.installs) == 1
    words = run.installs[0].split()
    assert words[words.index("-t") + 1] == "bookworm-backports"
    assert {"mesa-vulkan-drivers", "libvulkan1"} <= set(words)


def test_bookworm_with_backports_already_listed_adds_no_second_source(tmp_path):
    # One-line backports entry next to Debian's deb822 file.
    listed = {"apt/sources.list.d/backports.list": f"deb {MIRROR} bookworm-backports main\n"}
    run = run_renderer_step(tmp_path, "bookworm", None, more_files=listed)
    _assert_ok(run)
    assert not run.backports_source().exists()
    assert len(run.installs) == 1 and "-t bookworm-backports" in run.installs[0]


def test_commented_out_backports_entry_does_not_count(tmp_path):
    commented = {"apt/sources.list": f"# deb {MIRROR} bookworm-backports main\n"}
    run = run_renderer_step(tmp_path, "bookworm", None, more_files=commented)
    _assert_ok(run)
    assert f"URIs: {MIRROR}\n" in run.backports_source().read_text()


@pytest.mark.parametrize("codename", ["bookworm", "trixie"])
def test_new_mesa_installs_nothing(tmp_path, codename):
    run = run_renderer_step(tmp_path, codename, "25.0.7-2~bpo12+1" if codename == "bookworm" else TRIXIE_MESA)
    _assert_ok(run)
    assert run.apt_calls == []
    assert not run.backports_source().exists()
    assert "25.0.7 already installed" in run.stdout


@pytest.mark.parametrize("installed", [None, "24.2.8-1"], ids=["not-installed", "mesa-24.2"])
def test_trixie_installs_its_own_package(tmp_path, installed):
    run = run_renderer_step(tmp_path, "trixie", installed)
    _assert_ok(run)
    assert len(run.installs) == 1 and "-t" not in run.installs[0].split()
    assert list((run.etc / "apt" / "sources.list.d").iterdir()) == [run.etc / "apt" / "sources.list.d" / "debian.sources"]


def test_failing_apt_names_the_step_and_the_fix(tmp_path):
    run = run_renderer_step(tmp_path, "trixie", None, extra_env={"FAKE_APT_FAIL": "update"})
    assert run.returncode != 0
    assert 'step "renderer" failed' in run.stderr and "apt-get update" in run.stderr
    assert "to fix: install a Vulkan driver yourself" in run.stderr
    assert run.installs == []


def test_bookworm_without_a_debian_source_says_what_to_add(tmp_path):
    run = run_renderer_step(tmp_path, "bookworm", None, sources="none")
    assert run.returncode == 1
    assert "no enabled 'bookworm' entry" in run.stderr
    assert run.apt_calls == [] and not run.backports_source().exists()


def test_mesa_still_too_old_after_install_is_an_error(tmp_path):
    # Debian 13 with a (hypothetical) candidate older than 24.3: setup must not claim success.
    run = run_renderer_step(tmp_path, "trixie", None, extra_env={"FAKE_CANDIDATE": "24.2.8-1"})
    assert run.returncode == 1
    assert "Mesa Vulkan drivers are 24.2.8 after the install" in run.stderr
