# Shared by the scripts: install what a fresh Debian machine lacks, once.
# Source it; it defines ensure_apt, ensure_rust and target_dir. Everything they print goes to
# stderr, so that a script's --json output stays alone on stdout.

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
    $sudo apt-get update -qq >&2
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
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
            rustup component list --installed 2>/dev/null | grep -q "^$c" || rustup component add "$c" >&2
        done
    fi
}

# target_dir: where cargo puts its build output (CARGO_TARGET_DIR, a [build] target-dir of a
# cargo config, or ./target), from `cargo metadata`; the scripts find the binaries there.
target_dir() {
    local dir
    dir=$(cargo metadata --format-version 1 --no-deps --locked 2>/dev/null |
        sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p')
    if [ -z "$dir" ]; then
        echo "error: cargo metadata did not give the target directory" >&2
        exit 1
    fi
    printf '%s\n' "$dir"
}

# Build dependencies of the workspace (C toolchain and pkg-config for -sys crates; OpenCV 4.6
# with clang/libclang 14, which the opencv crate's binding generator needs, for the VPU) and
# the font `vcu plot` labels its PNGs with.
RACECARS_APT_PACKAGES=(build-essential pkg-config fonts-dejavu-core libopencv-dev clang libclang-dev)
