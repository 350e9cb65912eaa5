# Shared by the scripts: install what a fresh Debian machine lacks, once.
# Source it; it defines ensure_apt and ensure_rust.

# ensure_apt PKG...: install the Debian packages that are not installed yet.
ensure_apt() {
    local missing=()
    for p in "$@"; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
    done
    [ ${#missing[@]} -eq 0 ] && return 0
    echo "installing Debian packages: ${missing[*]}" >&2
    local sudo=""
    [ "$(id -u)" -ne 0 ] && sudo="sudo"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
}

# ensure_rust: cargo with rustfmt and clippy (the Rust toolchain is not a Debian package we can
# use: Debian's cargo is too old for edition 2024, so a rustup toolchain must be on the machine).
ensure_rust() {
    if ! command -v cargo >/dev/null 2>&1; then
        [ -x "$HOME/.cargo/bin/cargo" ] && export PATH="$HOME/.cargo/bin:$PATH"
    fi
    if ! command -v cargo >/dev/null 2>&1; then
        echo "error: cargo not found. Install a Rust toolchain >= 1.95 with rustup (https://rustup.rs)." >&2
        exit 1
    fi
    if command -v rustup >/dev/null 2>&1; then
        for c in rustfmt clippy; do
            rustup component list --installed 2>/dev/null | grep -q "^$c" || rustup component add "$c"
        done
    fi
}

# Build dependencies of the workspace (C toolchain and pkg-config for -sys crates; OpenCV 4.6
# with clang/libclang 14, which the opencv crate's binding generator needs, for the VPU) and
# the font `vcu plot` labels its PNGs with.
RACECARS_APT_PACKAGES=(build-essential pkg-config fonts-dejavu-core libopencv-dev clang libclang-dev)
