/* ARM semihosting (the "Semihosting for AArch32 and AArch64" specification, version 2): the debugger, here
 * QEMU's -semihosting, serves the target's file and console calls. M-profile: BKPT 0xAB, the operation in
 * r0, a pointer to its parameter block in r1, the result in r0. */
#ifndef QT_SEMIHOST_H
#define QT_SEMIHOST_H

#include <stdint.h>

enum {
    SH_OPEN = 0x01,
    SH_CLOSE = 0x02,
    SH_WRITE = 0x05,
    SH_READ = 0x06,
    SH_ISTTY = 0x09,
    SH_SEEK = 0x0A,
    SH_FLEN = 0x0C,
    SH_ERRNO = 0x13,
    SH_GET_CMDLINE = 0x15,
    SH_EXIT = 0x18,
    SH_EXIT_EXTENDED = 0x20
};

#define SH_ADP_STOPPED_APPLICATION_EXIT 0x20026u /* the reason code of a program's own exit */

static inline int32_t semihost(uint32_t op, const void *block)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = block;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return (int32_t)r0;
}

/* The program's arguments from SYS_GET_CMDLINE (QEMU: -semihosting-config arg=...), split at spaces into
 * argv (NULL-terminated); returns argc. */
int semihost_args(char **argv, int max);

#endif
