# Detections used by scripts/setup.sh, kept apart so that tests can run each one against
# a folder they make (source this file, then call the function). Each prints nothing and
# answers with its exit status.

# The folders bindgen's loader (clang-sys) searches for libclang on Linux, in its order.
libclang_dirs() {
  [ -n "${LIBCLANG_PATH:-}" ] && echo "$LIBCLANG_PATH"
  if command -v llvm-config >/dev/null 2>&1; then llvm-config --libdir 2>/dev/null || true; fi
  local d
  for d in /usr/lib/llvm-*/lib /usr/local/llvm*/lib /usr/lib64/llvm /usr/lib /usr/lib64 \
    /usr/local/lib /usr/local/lib64 /usr/lib/*-linux-gnu /usr/lib64/*-linux-gnu; do
    [ -d "$d" ] && echo "$d"
  done
  return 0
}

# True when one of the folders holds a library bindgen can load: libclang.so,
# libclang-N.so, libclang.so.N or libclang-N.so.N. Never libclang-cpp, which is a
# different library (pulled in by llvm) that bindgen cannot use.
has_libclang() {
  local d f name
  for d in "$@"; do
    for f in "$d"/libclang*.so*; do
      [ -e "$f" ] || continue
      name="${f##*/}"
      case "$name" in
        libclang-cpp*) continue ;;
        libclang.so | libclang.so.[0-9]* | libclang-[0-9]*.so | libclang-[0-9]*.so.[0-9]*) return 0 ;;
      esac
    done
  done
  return 1
}

# True when python3 can run pip (Debian ships pip as a separate package).
has_pip() {
  command -v python3 >/dev/null 2>&1 && python3 -m pip --version >/dev/null 2>&1
}

# True when a Python (python3, or the one named) can make a virtual environment with
# pip in it, as `rap sim setup` does (Debian ships ensurepip as python3-venv).
has_venv() {
  local python="${1:-python3}"
  command -v "$python" >/dev/null 2>&1 && "$python" -c "import ensurepip, venv" >/dev/null 2>&1
}

# How to run apt-get: nothing as root, "sudo" where sudo exists; fails when neither.
apt_runner() {
  if [ "$(id -u)" = 0 ]; then
    echo ""
  elif command -v sudo >/dev/null 2>&1; then
    echo "sudo"
  else
    return 1
  fi
}

# True when a CA bundle is there for cargo to fetch crates over HTTPS (a minimal Debian
# has none until ca-certificates is installed). With arguments, only those files count.
has_ca_bundle() {
  local f
  [ $# -gt 0 ] || set -- "${SSL_CERT_FILE:-}" "${CARGO_HTTP_CAINFO:-}" \
    /etc/ssl/certs/ca-certificates.crt /etc/pki/tls/certs/ca-bundle.crt /etc/ssl/cert.pem
  for f in "$@"; do
    [ -n "$f" ] && [ -s "$f" ] && return 0
  done
  return 1
}

# True when the browser tests of `rap serve` can run: Chromium and its WebDriver, from
# CHROMIUM and CHROMEDRIVER when set, else on PATH under Debian's names.
has_browser() {
  local browser="${CHROMIUM:-}" driver="${CHROMEDRIVER:-}"
  [ -n "$browser" ] || browser="$(command -v chromium || command -v chromium-browser || true)"
  [ -n "$driver" ] || driver="$(command -v chromedriver || true)"
  [ -n "$browser" ] && [ -x "$browser" ] && [ -n "$driver" ] && [ -x "$driver" ]
}

# True when the PDDL plan validator (PyPI's pddl-pyvalidator, module pyval) can be
# imported from the folder it was installed into with pip --target.
has_pyval() {
  [ -d "$1" ] && PYTHONPATH="$1" python3 -c "import pyval.cli" >/dev/null 2>&1
}
