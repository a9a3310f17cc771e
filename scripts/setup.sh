#!/usr/bin/env bash
# Set up gleam-ms on a fresh machine: a working Vulkan renderer for SAPIEN, a virtualenv and the package.
#
#   bash scripts/setup.sh            # venv in ./.venv
#   VENV=/path/to/venv bash scripts/setup.sh
#   TORCH_SPEC="torch" bash scripts/setup.sh   # e.g. a CUDA build on a GPU machine
#   SETUP_ONLY=renderer bash scripts/setup.sh  # one step: renderer, venv, torch, package or render-check
#
# On a machine without a usable Vulkan GPU, SAPIEN renders on the CPU through Mesa's lavapipe, which
# must be Mesa >= 24.3 (older ones lack VK_KHR_external_semaphore_fd: "failed to find a rendering
# device"). Debian 12 gets it from bookworm-backports (on the mirror its apt sources already use);
# Debian 13's own package is new enough. Every failure names the step and how to fix it.
set -Eeuo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}
SETUP_ETC=${SETUP_ETC:-/etc}  # where os-release and apt/ live (tests point it at a temporary tree)
SETUP_ONLY=${SETUP_ONLY:-}
STEPS=(renderer venv torch package render-check)
MESA_MIN=24.3
STEP="start"

log() { printf '\033[1m[setup]\033[0m %s\n' "$*"; }
die() { printf '\033[31m[setup] error:\033[0m %s: %s\n' "$STEP" "$*" >&2; exit 1; }

fix_for() {  # how to fix a failure in step $1
    case "$1" in
        renderer) echo "install a Vulkan driver yourself: Mesa >= $MESA_MIN (sudo apt-get install mesa-vulkan-drivers libvulkan1, on Debian 12 with -t bookworm-backports) or a GPU driver, then rerun; the apt message above says what went wrong" ;;
        venv) echo "install venv support for $PYTHON (Debian: sudo apt-get install python3-venv) or set PYTHON to a Python >= 3.10, then rerun" ;;
        torch) echo "check that PyPI is reachable, or set TORCH_SPEC to a torch build for this machine (e.g. TORCH_SPEC=torch), then rerun" ;;
        package) echo "pip's message above names the package that failed; check that PyPI is reachable, then rerun" ;;
        render-check) echo "run $VENV/bin/python -m gleam_ms.tools.check_renderer for details; on a CPU SAPIEN needs Mesa >= $MESA_MIN (SETUP_ONLY=renderer bash scripts/setup.sh)" ;;
        *) echo "see the message above" ;;
    esac
}

on_error() {  # ERR trap: name the failing step and the fix, once (subshells leave it to the main shell)
    local rc=$1 line=$2 cmd=$3
    [ "$BASHPID" = "$$" ] || exit "$rc"
    trap - ERR
    printf '\033[31m[setup] error:\033[0m step "%s" failed (exit %s, scripts/setup.sh line %s: %s)\n' \
        "$STEP" "$rc" "$line" "$cmd" >&2
    printf '[setup] to fix: %s\n' "$(fix_for "$STEP")" >&2
    exit "$rc"
}
trap 'on_error $? $LINENO "$BASH_COMMAND"' ERR

# ------------------------------------------------------------------ renderer
mesa_version() {  # prints the installed mesa-vulkan-drivers version, or nothing (never fails)
    # dpkg-query exits 1 for a package that was never installed; under pipefail that must not end setup.
    local raw
    raw=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null) || raw=""
    printf '%s' "$raw" | sed -E 's/^[0-9]+://; s/[-+~].*//'
}

version_at_least() {  # version_at_least 25.0.7 24.3
    [ "$(printf '%s\n%s\n' "$2" "$1" | sort -V | head -n1)" = "$2" ]
}

os_codename() {  # VERSION_CODENAME from os-release (read in a subshell: its variables stay out of ours)
    [ -r "$SETUP_ETC/os-release" ] || return 0
    (. "$SETUP_ETC/os-release" && printf '%s' "${VERSION_CODENAME:-}")
}

apt_mirror_for() {  # apt_mirror_for SUITE: the URI of an enabled Debian source for SUITE, or nothing
    local suite=$1 apt=$SETUP_ETC/apt f
    local deb822=() one_line=()
    for f in "$apt"/sources.list.d/*.sources; do [ -f "$f" ] && deb822+=("$f"); done
    for f in "$apt"/sources.list "$apt"/sources.list.d/*.list; do [ -f "$f" ] && one_line+=("$f"); done
    local uri=""
    if [ ${#deb822[@]} -gt 0 ]; then  # deb822 stanzas: Types / URIs / Suites [/ Enabled]
        uri=$(awk -v suite="$suite" 'BEGIN { RS = ""; FS = "\n" }
            {
                uri = ""; has_suite = 0; is_deb = 0; enabled = 1
                for (i = 1; i <= NF; i++) {
                    line = $i
                    if (line ~ /^[ \t]*#/) continue
                    key = tolower(line); sub(/:.*/, "", key)
                    sub(/^[^:]*:[ \t]*/, "", line)
                    n = split(line, w, /[ \t]+/)
                    if (key == "uris") uri = w[1]
                    else if (key == "enabled") enabled = (tolower(w[1]) != "no")
                    else for (k = 1; k <= n; k++) {
                        if (key == "suites" && w[k] == suite) has_suite = 1
                        if (key == "types" && w[k] == "deb") is_deb = 1
                    }
                }
                if (uri != "" && has_suite && is_deb && enabled) { print uri; exit }
            }' "${deb822[@]}")
    fi
    if [ -z "$uri" ] && [ ${#one_line[@]} -gt 0 ]; then  # one-line entries: deb [options] URI SUITE COMPONENTS...
        uri=$(awk -v suite="$suite" '/^[ \t]*deb[ \t]/ { sub(/\[[^]]*\]/, ""); if ($3 == suite) { print $2; exit } }' \
            "${one_line[@]}")
    fi
    printf '%s' "$uri"
}

add_backports_source() {  # add_backports_source CODENAME: a deb822 source for CODENAME-backports on the same mirror
    local codename=$1 uri src
    uri=$(apt_mirror_for "$codename")
    [ -n "$uri" ] || die "no enabled '$codename' entry in $SETUP_ETC/apt/sources.list or sources.list.d/ to take the Debian mirror from; add one (or a $codename-backports entry) and rerun"
    src=$SETUP_ETC/apt/sources.list.d/$codename-backports.sources
    log "adding $codename-backports ($uri) for Mesa >= $MESA_MIN: $src"
    printf 'Types: deb\nURIs: %s\nSuites: %s-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
        "$uri" "$codename" | $SUDO tee "$src" >/dev/null
}

install_renderer() {
    command -v apt-get >/dev/null || { log "no apt-get: install a Vulkan driver (Mesa >= $MESA_MIN lavapipe or a GPU driver) yourself"; return 0; }
    SUDO=""
    if [ "$(id -u)" -ne 0 ]; then
        command -v sudo >/dev/null || { log "not root and no sudo: skipping system packages"; return 0; }
        SUDO="sudo"
    fi
    local have codename suite_opt=()
    have=$(mesa_version)
    if [ -n "$have" ] && version_at_least "$have" "$MESA_MIN"; then
        log "Mesa Vulkan drivers $have already installed"
        return 0
    fi
    codename=$(os_codename)
    if [ "$codename" = "bookworm" ]; then
        [ -n "$(apt_mirror_for bookworm-backports)" ] || add_backports_source bookworm
        suite_opt=(-t bookworm-backports)
    fi
    log "installing mesa-vulkan-drivers ${suite_opt[*]:-}(installed: ${have:-none})"
    $SUDO apt-get update -qq
    # env, not a prefix assignment: sudo drops the caller's environment.
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${suite_opt[@]}" mesa-vulkan-drivers libvulkan1 >/dev/null
    have=$(mesa_version)
    version_at_least "${have:-0}" "$MESA_MIN" \
        || die "Mesa Vulkan drivers are ${have:-missing} after the install; SAPIEN needs >= $MESA_MIN on a CPU: $(fix_for renderer)"
    log "Mesa Vulkan drivers $have installed"
}

step_renderer() {
    if command -v nvidia-smi >/dev/null 2>&1; then
        log "NVIDIA driver found: not installing lavapipe"
        return 0
    fi
    install_renderer
}

# ------------------------------------------------------------------ Python
step_venv() {
    [ -x "$VENV/bin/python" ] && return 0
    log "creating virtualenv $VENV"
    "$PYTHON" -m venv "$VENV"
}

step_torch() {
    "$VENV/bin/python" -c "import torch" 2>/dev/null && return 0
    # Pin first: a bare torch requirement can pull a multi-GB CUDA build on a CPU machine.
    log "installing $TORCH_SPEC"
    "$VENV/bin/python" -m pip install -q "$TORCH_SPEC"
}

step_package() {
    log "installing gleam-ms (editable) and test tools"
    "$VENV/bin/python" -m pip install -q -e ".[dev,ray,rerun]"
}

step_render_check() {
    log "checking that SAPIEN can render"
    "$VENV/bin/python" -m gleam_ms.tools.check_renderer || die "SAPIEN cannot render (message above): $(fix_for render-check)"
}

# ------------------------------------------------------------------ main
if [ -n "$SETUP_ONLY" ] && [[ " ${STEPS[*]} " != *" $SETUP_ONLY "* ]]; then
    die "SETUP_ONLY=$SETUP_ONLY is not a step; choose one of: ${STEPS[*]}"
fi
for STEP in "${STEPS[@]}"; do
    [ -z "$SETUP_ONLY" ] || [ "$SETUP_ONLY" = "$STEP" ] || continue
    "step_${STEP//-/_}"
done
STEP="done"
if [ -z "$SETUP_ONLY" ]; then log "done: $VENV is ready"; else log "done: step $SETUP_ONLY"; fi
