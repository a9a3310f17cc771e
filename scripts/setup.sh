#!/usr/bin/env bash
# Set up gleam-ms on a fresh machine: a working Vulkan renderer for SAPIEN, a virtualenv and the package.
#
#   bash scripts/setup.sh            # venv in ./.venv
#   VENV=/path/to/venv bash scripts/setup.sh
#   TORCH_SPEC="torch" bash scripts/setup.sh   # e.g. a CUDA build on a GPU machine
#
# On a machine without a usable Vulkan GPU, SAPIEN renders on the CPU through Mesa's lavapipe, which
# must be Mesa >= 24.3 (older ones lack VK_KHR_external_semaphore_fd: "failed to find a rendering
# device"). Debian 12 gets it from bookworm-backports; Debian 13's own package is new enough.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}

log() { printf '\033[1m[setup]\033[0m %s\n' "$*"; }
die() { printf '\033[31m[setup] error:\033[0m %s\n' "$*" >&2; exit 1; }

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null && SUDO="sudo" || log "not root and no sudo: skipping system packages"
fi

mesa_version() {  # prints the installed mesa-vulkan-drivers version, or nothing
    dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null | sed -E 's/^[0-9]+://; s/[-+~].*//'
}

version_at_least() {  # version_at_least 25.0.7 24.3
    [ "$(printf '%s\n%s\n' "$2" "$1" | sort -V | head -n1)" = "$2" ]
}

install_renderer() {
    command -v apt-get >/dev/null || { log "no apt-get: install a Vulkan driver (Mesa >= 24.3 lavapipe or a GPU driver) yourself"; return; }
    [ -n "$SUDO" ] || [ "$(id -u)" -eq 0 ] || return 0
    local have; have=$(mesa_version)
    if [ -n "$have" ] && version_at_least "$have" 24.3; then
        log "Mesa Vulkan drivers $have already installed"
        return
    fi
    . /etc/os-release
    local suite_opt=()
    if [ "${VERSION_CODENAME:-}" = "bookworm" ]; then
        local src=/etc/apt/sources.list.d/bookworm-backports.sources
        if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
            # Reuse the mirror the machine already uses for Debian rather than naming one here.
            local uri
            uri=$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null || true)
            [ -n "$uri" ] || uri=$(awk '/^deb / && $3 ~ /^bookworm$/ {print $2; exit}' /etc/apt/sources.list 2>/dev/null || true)
            [ -n "$uri" ] || die "cannot find the Debian mirror in /etc/apt to add bookworm-backports"
            log "adding bookworm-backports ($uri) for Mesa >= 24.3"
            printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' "$uri" \
                | $SUDO tee "$src" >/dev/null
        fi
        suite_opt=(-t bookworm-backports)
    fi
    log "installing mesa-vulkan-drivers ${suite_opt[*]:-}"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${suite_opt[@]}" mesa-vulkan-drivers libvulkan1 >/dev/null
    have=$(mesa_version)
    version_at_least "${have:-0}" 24.3 || die "Mesa Vulkan drivers are ${have:-missing}; SAPIEN needs >= 24.3 on CPU"
}

if ! command -v nvidia-smi >/dev/null 2>&1; then
    install_renderer
fi

if [ ! -x "$VENV/bin/python" ]; then
    log "creating virtualenv $VENV"
    "$PYTHON" -m venv "$VENV"
fi
PIP=("$VENV/bin/python" -m pip)
if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
    # Pin first: a bare torch requirement can pull a multi-GB CUDA build on a CPU machine.
    log "installing $TORCH_SPEC"
    "${PIP[@]}" install -q "$TORCH_SPEC"
fi
log "installing gleam-ms (editable) and test tools"
"${PIP[@]}" install -q -e ".[dev]"

log "checking that SAPIEN can render"
"$VENV/bin/python" -m gleam_ms.check_renderer || die "SAPIEN cannot render: see the message above"
log "done: $VENV is ready"
