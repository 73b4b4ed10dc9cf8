/*
 * LD_PRELOAD wrapper around ptrace() for Debian's user-mode Linux (linux.uml, 6.1) on hosts
 * whose XSAVE area is larger than UML's fixed buffer (AVX-512 / AMX CPUs).
 *
 * Why: UML saves and restores each guest process's FPU state with
 * PTRACE_GETREGSET / PTRACE_SETREGSET (NT_X86_XSTATE) into a buffer of a size fixed at
 * build time (832 bytes: legacy area, XSAVE header, AVX). A short GET is fine (the host
 * copies what fits), but the host kernel refuses a SET whose length is not its whole
 * XSAVE size with EFAULT, and UML panics at boot ("ptrace set fp regs failed, errno = 14").
 *
 * What it does: it keeps one full-size shadow buffer per UML buffer (keyed by the buffer's
 * address, which is per guest task). On GET it fetches the host's whole state into the
 * shadow and hands UML the first bytes it asked for; on SET it lays UML's bytes over the
 * shadow and passes the whole size. So the state beyond UML's buffer (the upper halves of
 * the AVX-512 registers, AMX tiles) travels with the task whose state it is, instead of
 * being dropped or taken from another task. A SET for a buffer never fetched starts from
 * the tracee's current state. Every other request goes straight to the real ptrace().
 *
 * Built by tools/test-kernel-can with gcc at test time: gcc -shared -fPIC -O2 ... -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/types.h>
#include <sys/uio.h>

#ifndef NT_X86_XSTATE
#define NT_X86_XSTATE 0x202
#endif

typedef long (*ptrace_fn)(int, pid_t, void *, void *);

static ptrace_fn real_ptrace;
static size_t full_size;          /* the host's XSAVE size, learnt from the first GET */

struct shadow {
    void *key;                    /* UML's buffer */
    unsigned char *full;          /* full_size bytes */
};

static struct shadow *shadows;
static size_t n_shadows, cap_shadows;

static ptrace_fn get_real(void)
{
    if (!real_ptrace)
        real_ptrace = (ptrace_fn)dlsym(RTLD_NEXT, "ptrace");
    return real_ptrace;
}

/* The host's whole XSAVE size: a GET with a generous buffer returns it in iov_len. */
static int learn_full_size(pid_t pid)
{
    if (full_size)
        return 0;
    size_t probe = 1 << 16;
    unsigned char *buf = malloc(probe);
    if (!buf)
        return -1;
    struct iovec iov = {buf, probe};
    long r = get_real()(PTRACE_GETREGSET, pid, (void *)(uintptr_t)NT_X86_XSTATE, &iov);
    free(buf);
    if (r < 0)
        return -1;
    full_size = iov.iov_len;
    return 0;
}

/* Guest tasks come and go, but their buffers live at a bounded set of addresses: a linear
 * table is enough (a few hundred entries at most in a test run). */
static struct shadow *find_shadow(void *key, int create)
{
    for (size_t i = 0; i < n_shadows; i++)
        if (shadows[i].key == key)
            return &shadows[i];
    if (!create)
        return NULL;
    if (n_shadows == cap_shadows) {
        size_t cap = cap_shadows ? 2 * cap_shadows : 64;
        struct shadow *grown = realloc(shadows, cap * sizeof *grown);
        if (!grown)
            return NULL;
        shadows = grown;
        cap_shadows = cap;
    }
    unsigned char *full = calloc(1, full_size);
    if (!full)
        return NULL;
    shadows[n_shadows].key = key;
    shadows[n_shadows].full = full;
    return &shadows[n_shadows++];
}

long ptrace(enum __ptrace_request request, ...)
{
    va_list ap;
    va_start(ap, request);
    pid_t pid = va_arg(ap, pid_t);
    void *addr = va_arg(ap, void *);
    void *data = va_arg(ap, void *);
    va_end(ap);

    ptrace_fn real = get_real();
    if (!real) {
        errno = ENOSYS;
        return -1;
    }
    int regset = (request == PTRACE_GETREGSET || request == PTRACE_SETREGSET) &&
                 (uintptr_t)addr == NT_X86_XSTATE && data != NULL;
    if (!regset || learn_full_size(pid) < 0)
        return real(request, pid, addr, data);
    struct iovec *uml = data;
    if (uml->iov_len >= full_size)             /* UML's buffer is big enough: nothing to do */
        return real(request, pid, addr, data);

    if (request == PTRACE_GETREGSET) {
        struct shadow *s = find_shadow(uml->iov_base, 1);
        if (!s)
            return real(request, pid, addr, data);
        struct iovec iov = {s->full, full_size};
        long r = real(PTRACE_GETREGSET, pid, addr, &iov);
        if (r < 0)
            return r;
        memcpy(uml->iov_base, s->full, uml->iov_len);   /* UML's length stays as it asked */
        return r;
    }

    struct shadow *s = find_shadow(uml->iov_base, 0);
    if (!s) {                                  /* never fetched: start from the tracee's state */
        s = find_shadow(uml->iov_base, 1);
        if (!s)
            return real(request, pid, addr, data);
        struct iovec cur = {s->full, full_size};
        long r = real(PTRACE_GETREGSET, pid, addr, &cur);
        if (r < 0)
            return r;
    }
    memcpy(s->full, uml->iov_base, uml->iov_len);
    struct iovec iov = {s->full, full_size};
    return real(PTRACE_SETREGSET, pid, addr, &iov);
}
