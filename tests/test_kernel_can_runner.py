"""tools/test-kernel-can itself, on the host: the ptrace wrapper it builds for the guest, and
what it does where the guest cannot boot (say why; the kernel_can tests skip: exit 0)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "tools" / "kernel-can"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed (tools/test-kernel-can installs it)")
    out = tmp_path_factory.mktemp("xstate")
    so, exe = out / "ptrace_xstate.so", out / "xstate_selftest"
    for cmd in (["gcc", "-shared", "-fPIC", "-O2", "-Wall", "-Werror", "-o", str(so), str(SRC / "ptrace_xstate.c"), "-ldl"],
                ["gcc", "-O2", "-Wall", "-Werror", "-o", str(exe), str(SRC / "xstate_selftest.c")]):
        done = subprocess.run(cmd, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
    return so, exe


@pytest.mark.parametrize("short_len", [832, 576])
def test_the_ptrace_wrapper_passes_a_short_xstate_set_and_keeps_the_state_past_it(built, short_len):
    """832 bytes is UML 6.1's buffer on AVX-512 hosts; 576 (legacy area + header) is short of
    any AVX host's area, so the wrapper's path runs on this machine too."""
    so, exe = built
    plain = subprocess.run([str(exe), str(short_len)], capture_output=True, text=True)
    if plain.returncode == 4:
        pytest.skip(plain.stdout.strip())
    if plain.returncode not in (0, 3):
        pytest.skip(f"ptrace does not work here: {plain.stdout.strip() or plain.stderr.strip()}")
    wrapped = subprocess.run([str(exe), str(short_len)], capture_output=True, text=True,
                             env={**os.environ, "LD_PRELOAD": str(so)})
    assert wrapped.returncode == 0, wrapped.stdout
    assert "works and keeps the rest" in wrapped.stdout
    # Without the wrapper this host refuses the short SET (EFAULT), which is what UML hits.
    assert plain.returncode == 3 and "refused" in plain.stdout, plain.stdout


def test_where_the_guest_cannot_boot_the_runner_says_why_and_the_tests_skip_with_that_reason(tmp_path):
    needed = ["gcc", "insmod", "ip", "canplayer"]
    missing = [t for t in needed if shutil.which(t) is None]
    if missing:
        pytest.skip(f"{', '.join(missing)} not installed: the runner would install packages first")
    fake = tmp_path / "linux.uml"
    # what the packaged kernel prints on an AVX-512 host without the wrapper; it exits 0
    fake.write_text("#!/bin/sh\necho 'userspace - ptrace set fp regs failed, errno = 14'\n"
                    "echo 'Kernel panic - not syncing: Attempted to kill init!'\nexit 0\n")
    fake.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTOR_TWIN_KERNEL_CAN")}
    done = subprocess.run(["bash", str(ROOT / "tools" / "test-kernel-can"), "-q", "-rs", "-p", "no:cacheprovider"],
                          capture_output=True, text=True, env={**env, "KERNEL_CAN_UML": str(fake)}, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    why = "exited 0 before the guest's init ran: userspace - ptrace set fp regs failed, errno = 14"
    assert f"test-kernel-can: the guest cannot boot: {fake} {why}" in done.stderr, done.stderr
    summary = done.stdout.strip().splitlines()[-1]
    assert " skipped" in summary and "passed" not in summary and "failed" not in summary, summary
    assert "SKIPPED" in done.stdout and why in done.stdout, done.stdout
