/*
 * Self-test of ptrace_xstate.so, run by tools/test-kernel-can before it boots the guest.
 *
 * Does to a traced child what UML does to its guest processes: GET the FPU state with
 * PTRACE_GETREGSET (NT_X86_XSTATE) into a buffer shorter than the host's XSAVE area,
 * change a register in it (xmm0), SET it back with the short length. Then it reads the
 * whole area back and checks that xmm0 holds the new value and that everything past the
 * short buffer is what it was before (the state UML cannot see must not be lost).
 *
 * Prints one line. Exit 0: the short SET worked and the state is right; 3: the host refused
 * the short SET (what the wrapper is for; expected without LD_PRELOAD on hosts whose XSAVE
 * area is larger); 4: the host's area is no larger than the short buffer (nothing to test);
 * 1: anything else (a wrong state is a failure of the wrapper).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/uio.h>
#include <sys/wait.h>
#include <unistd.h>

#ifndef NT_X86_XSTATE
#define NT_X86_XSTATE 0x202
#endif

#define XMM0_OFFSET 160           /* FXSAVE layout: xmm0 starts at byte 160 */
#define YMM0_HI_OFFSET 576        /* standard XSAVE layout: the AVX component (upper halves) */

static const unsigned char ymm_pattern[32] = {
    1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16,
    0xF1, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8, 0xF9, 0xFA, 0xFB, 0xFC, 0xFD, 0xFE, 0xEF, 0xEE};

/* Stop for the tracer with a known value in ymm0, so the state past a short buffer is not
 * all zeros (which a wrapper that dropped it would also "keep"). The load and the kill
 * are one asm block: no library code runs in between that could touch ymm0. */
static void stop_with_pattern(void)
{
    if (!__builtin_cpu_supports("avx")) {
        raise(SIGSTOP);
        return;
    }
    long pid = getpid();
    __asm__ volatile("vmovdqu (%0), %%ymm0\n\t"
                     "mov $62, %%eax\n\t"      /* SYS_kill */
                     "mov %1, %%rdi\n\t"
                     "mov $19, %%esi\n\t"      /* SIGSTOP */
                     "syscall\n\t"
                     : : "r"(ymm_pattern), "r"(pid)
                     : "rax", "rdi", "rsi", "rcx", "r11", "memory", "xmm0");
}

int main(int argc, char **argv)
{
    /* UML 6.1's buffer is 832 bytes; any length below the host's size exercises the path. */
    size_t short_len = argc > 1 ? (size_t)atoi(argv[1]) : 832;
    pid_t child = fork();
    if (child < 0) {
        perror("fork");
        return 1;
    }
    if (child == 0) {
        if (ptrace(PTRACE_TRACEME, 0, NULL, NULL) < 0)
            _exit(1);
        stop_with_pattern();
        _exit(0);
    }
    int status, rc = 1;
    if (waitpid(child, &status, 0) < 0 || !WIFSTOPPED(status)) {
        printf("xstate self-test: the child did not stop under ptrace (status %d)\n", status);
        return 1;
    }
    static unsigned char before[1 << 16], uml[1 << 16], after[1 << 16];
    struct iovec full = {before, sizeof before};
    if (ptrace(PTRACE_GETREGSET, child, (void *)NT_X86_XSTATE, &full) < 0) {
        printf("xstate self-test: PTRACE_GETREGSET failed: %s\n", strerror(errno));
        goto out;
    }
    size_t size = full.iov_len;
    int have_pattern = size >= YMM0_HI_OFFSET + 16 &&
                       memcmp(before + YMM0_HI_OFFSET, ymm_pattern + 16, 16) == 0;
    if (size <= short_len) {
        printf("xstate self-test: the host's XSAVE area is %zu bytes, not larger than %zu: nothing to wrap\n",
               size, short_len);
        rc = 4;
        goto out;
    }
    struct iovec part = {uml, short_len};
    if (ptrace(PTRACE_GETREGSET, child, (void *)NT_X86_XSTATE, &part) < 0 || part.iov_len != short_len) {
        printf("xstate self-test: short PTRACE_GETREGSET failed: %s (length %zu)\n", strerror(errno),
               part.iov_len);
        goto out;
    }
    for (int i = 0; i < 16; i++)
        uml[XMM0_OFFSET + i] = (unsigned char)(0xA5 ^ i);
    part.iov_len = short_len;
    if (ptrace(PTRACE_SETREGSET, child, (void *)NT_X86_XSTATE, &part) < 0) {
        int e = errno;
        printf("xstate self-test: the host refused a %zu-byte PTRACE_SETREGSET of its %zu-byte XSAVE area: %s\n",
               short_len, size, strerror(e));
        rc = e == EFAULT || e == EINVAL ? 3 : 1;
        goto out;
    }
    struct iovec back = {after, sizeof after};
    if (ptrace(PTRACE_GETREGSET, child, (void *)NT_X86_XSTATE, &back) < 0 || back.iov_len != size) {
        printf("xstate self-test: PTRACE_GETREGSET after the SET failed: %s\n", strerror(errno));
        goto out;
    }
    if (memcmp(after + XMM0_OFFSET, uml + XMM0_OFFSET, 16) != 0) {
        printf("xstate self-test: xmm0 did not take the value set through the %zu-byte buffer\n", short_len);
        goto out;
    }
    if (memcmp(after + short_len, before + short_len, size - short_len) != 0) {
        printf("xstate self-test: the state past byte %zu changed after a %zu-byte SET\n", short_len, short_len);
        goto out;
    }
    printf("xstate self-test: a %zu-byte SET of the %zu-byte XSAVE area works and keeps the rest%s\n",
           short_len, size, have_pattern && short_len <= YMM0_HI_OFFSET ? " (ymm0's upper half among it)" : "");
    rc = 0;
out:
    kill(child, SIGKILL);
    waitpid(child, &status, 0);
    return rc;
}
