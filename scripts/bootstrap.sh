#!/usr/bin/env bash
# Everything a fresh Debian machine with python3 and gcc needs: Debian packages (as root, only if
# missing), a local virtual environment from the pinned requirements, this package, and the FMUs.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

need_deb=()
command -v gcc >/dev/null || need_deb+=(gcc)
command -v valgrind >/dev/null || need_deb+=(valgrind)
command -v cmake >/dev/null || need_deb+=(cmake)          # fmpy compiles source FMUs with it
command -v clang >/dev/null || need_deb+=(clang)
ldconfig -p 2>/dev/null | grep -q 'libtbb.so.12' || need_deb+=(libtbb12)     # ecospy's runtime
dpkg -s libclang-rt-14-dev >/dev/null 2>&1 || need_deb+=(libclang-rt-14-dev) # libFuzzer/ASan runtime
# cross toolchains and emulators of the Windows and ARM binaries (fmus/build.py, tests/test_cross_platform*.py)
command -v x86_64-w64-mingw32-gcc >/dev/null || need_deb+=(gcc-mingw-w64-x86-64)
command -v wine >/dev/null || need_deb+=(wine64 wine)
command -v aarch64-linux-gnu-gcc >/dev/null || need_deb+=(gcc-aarch64-linux-gnu)
[ -e /usr/aarch64-linux-gnu/include/stdio.h ] || need_deb+=(libc6-dev-arm64-cross)
command -v qemu-aarch64-static >/dev/null || need_deb+=(qemu-user-static)
python3 -c 'import ensurepip' 2>/dev/null || need_deb+=(python3-venv)
if [ ${#need_deb[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "bootstrap: installing Debian packages: ${need_deb[*]}"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_deb[@]}" >/dev/null
  else
    echo "bootstrap: missing Debian packages (${need_deb[*]}); install them as root" >&2
  fi
fi

if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
stamp=.venv/.requirements.sha
want=$(sha256sum requirements.txt pyproject.toml | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  .venv/bin/python -m pip install -q --disable-pip-version-check -r requirements.txt
  .venv/bin/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
  echo "$want" > "$stamp"
fi

.venv/bin/python fmus/build.py --out build
# The system description other engines open (SSP 1.0: SystemStructure.ssd + both FMUs).
.venv/bin/rov-cosim pack-ssp --plant build/ROVPlant.fmu --controller build/ROVController.fmu -o build/rov_system.ssp
# The same system with the FMI 3.0 pair (build/fmi3/), for importers that prefer FMI 3.0.
.venv/bin/rov-cosim pack-ssp --fmus build/fmi3 -o build/rov_system_fmi3.ssp
