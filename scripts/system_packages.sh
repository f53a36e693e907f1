# Sourced by test.sh before the full tier: the Debian packages its tests run.
# Missing ones are installed when run as root (as on CI); otherwise the tests do not
# start and one line names what to install.
#   valgrind               the native FMUs' memory tests (tests/test_native_fmi.py)
#   gcc-mingw-w64-x86-64   their win64 DLLs, cross-compiled (tests/test_native_windows.py)
#   wine64                 which run them (Debian puts wine in /usr/lib/wine/, off PATH)
#   openssl                the TLS cluster's CA and certificates (tests/test_sweep_tls.py)
#   libtbb12               Intel TBB's runtime, which ecos's library links (tests/test_systems.py)
#   gcc-arm-none-eabi      the Cortex-M cross compiler of the processor-in-the-loop ELF files,
#   libnewlib-arm-none-eabi  their C library (libc, libm) (tests/test_target.py),
#   qemu-system-arm        which emulates the boards they run on (mps2-an500: Cortex-M7)
missing_packages() {
    command -v valgrind >/dev/null 2>&1 || echo valgrind
    command -v x86_64-w64-mingw32-gcc >/dev/null 2>&1 || echo gcc-mingw-w64-x86-64
    if ! [ -x /usr/lib/wine/wine64 ] && ! command -v wine64 >/dev/null 2>&1 \
            && ! command -v wine >/dev/null 2>&1; then
        echo wine64
    fi
    command -v openssl >/dev/null 2>&1 || echo openssl
    /sbin/ldconfig -p 2>/dev/null | grep -q 'libtbb\.so\.12' || echo libtbb12
    command -v arm-none-eabi-gcc >/dev/null 2>&1 || echo gcc-arm-none-eabi
    [ -f /usr/lib/arm-none-eabi/lib/libc.a ] || echo libnewlib-arm-none-eabi
    command -v qemu-system-arm >/dev/null 2>&1 || echo qemu-system-arm
}
require_system_packages() {
    local packages
    packages="$(missing_packages | tr '\n' ' ')"
    packages="${packages% }"
    [ -n "$packages" ] || return 0
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "installing $packages (apt-get)" >&2
        DEBIAN_FRONTEND=noninteractive apt-get update -qq
        # shellcheck disable=SC2086
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
            $packages >/dev/null
    else
        echo "test.sh: the tests need the Debian packages $packages:" \
             "sudo apt-get install $packages (or run the fast tier: scripts/test.sh --fast)" >&2
        exit 1
    fi
}
