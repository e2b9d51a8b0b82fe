/* newlib's system calls over semihosting (semihost.h): files and the console by the host, the exit status by
 * SYS_EXIT_EXTENDED, the heap between the end of .bss and the stack's reserve (the linker script's symbols). */
#include "semihost.h"

#include <errno.h>
#include <fcntl.h>
#include <stdint.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>

#define MAX_FILES 8

typedef struct {
    int32_t handle; /* the host's, -1 when the slot is free */
    long pos;       /* bytes from the start: newlib's ftell asks lseek(fd, 0, SEEK_CUR) */
} file_t;

static file_t files[MAX_FILES];
static int files_ready;

static int32_t open_host(const char *name, uint32_t mode)
{
    uint32_t block[3] = {(uint32_t)(uintptr_t)name, mode, (uint32_t)strlen(name)};
    return semihost(SH_OPEN, block);
}

/* stdin, stdout, stderr: the host's console (":tt" opened for reading, writing, appending). */
static void files_init(void)
{
    for (int i = 0; i < MAX_FILES; ++i) {
        files[i].handle = -1;
        files[i].pos = 0;
    }
    files[0].handle = open_host(":tt", 0u);
    files[1].handle = open_host(":tt", 4u);
    files[2].handle = open_host(":tt", 8u);
    files_ready = 1;
}

static file_t *file_of(int fd)
{
    if (!files_ready) files_init();
    if (fd < 0 || fd >= MAX_FILES || files[fd].handle < 0) {
        errno = EBADF;
        return NULL;
    }
    return &files[fd];
}

int semihost_args(char **argv, int max)
{
    static char line[1024];
    uint32_t block[2] = {(uint32_t)(uintptr_t)line, sizeof line - 1u};
    int argc = 0;
    if (semihost(SH_GET_CMDLINE, block) != 0) block[1] = 0;
    line[block[1]] = '\0';
    for (char *p = line; *p && argc < max - 1;) {
        while (*p == ' ') *p++ = '\0';
        if (!*p) break;
        argv[argc++] = p;
        while (*p && *p != ' ') ++p;
    }
    argv[argc] = NULL;
    return argc;
}

int _open(const char *name, int flags, ...);
int _open(const char *name, int flags, ...)
{
    /* fopen's modes as semihosting's: 1 "rb", 3 "r+b", 5 "wb", 7 "w+b", 9 "ab", 11 "a+b" */
    uint32_t mode = 1u;
    if (flags & O_APPEND) mode = 9u;
    else if (flags & O_TRUNC) mode = 5u;
    if ((flags & O_ACCMODE) == O_RDWR) mode += 2u;
    if (!files_ready) files_init();
    for (int fd = 3; fd < MAX_FILES; ++fd) {
        if (files[fd].handle < 0) {
            int32_t h = open_host(name, mode);
            if (h < 0) {
                errno = ENOENT;
                return -1;
            }
            files[fd].handle = h;
            files[fd].pos = 0;
            return fd;
        }
    }
    errno = EMFILE;
    return -1;
}

int _close(int fd);
int _close(int fd)
{
    file_t *f = file_of(fd);
    if (!f) return -1;
    if (fd > 2) {
        uint32_t block[1] = {(uint32_t)f->handle};
        semihost(SH_CLOSE, block);
        f->handle = -1;
    }
    return 0;
}

int _write(int fd, const void *buf, size_t n);
int _write(int fd, const void *buf, size_t n)
{
    file_t *f = file_of(fd);
    if (!f) return -1;
    uint32_t block[3] = {(uint32_t)f->handle, (uint32_t)(uintptr_t)buf, (uint32_t)n};
    int32_t left = semihost(SH_WRITE, block); /* bytes not written */
    f->pos += (long)n - left;
    return (int)((int32_t)n - left);
}

int _read(int fd, void *buf, size_t n);
int _read(int fd, void *buf, size_t n)
{
    file_t *f = file_of(fd);
    if (!f) return -1;
    uint32_t block[3] = {(uint32_t)f->handle, (uint32_t)(uintptr_t)buf, (uint32_t)n};
    int32_t left = semihost(SH_READ, block); /* bytes not read */
    if (left < 0) return -1;
    f->pos += (long)n - left;
    return (int)((int32_t)n - left);
}

off_t _lseek(int fd, off_t offset, int whence);
off_t _lseek(int fd, off_t offset, int whence)
{
    file_t *f = file_of(fd);
    if (!f) return -1;
    long target = (long)offset;
    if (whence == SEEK_CUR) target += f->pos;
    else if (whence == SEEK_END) {
        uint32_t block[1] = {(uint32_t)f->handle};
        int32_t len = semihost(SH_FLEN, block);
        if (len < 0) return -1;
        target += len;
    }
    uint32_t block[2] = {(uint32_t)f->handle, (uint32_t)target};
    if (semihost(SH_SEEK, block) != 0) {
        errno = EINVAL;
        return -1;
    }
    f->pos = target;
    return (off_t)target;
}

int _isatty(int fd);
int _isatty(int fd)
{
    file_t *f = file_of(fd);
    if (!f) return 0;
    uint32_t block[1] = {(uint32_t)f->handle};
    return semihost(SH_ISTTY, block) == 1;
}

int _fstat(int fd, struct stat *st);
int _fstat(int fd, struct stat *st)
{
    memset(st, 0, sizeof *st);
    st->st_mode = _isatty(fd) ? S_IFCHR : S_IFREG;
    return 0;
}

void _exit(int status) __attribute__((noreturn));
void _exit(int status)
{
    uint32_t block[2] = {SH_ADP_STOPPED_APPLICATION_EXIT, (uint32_t)status};
    semihost(SH_EXIT_EXTENDED, block);
    for (;;) {
    }
}

int _kill(int pid, int sig);
int _kill(int pid, int sig)
{
    (void)pid;
    _exit(128 + sig); /* abort() raises SIGABRT: a failed run */
}

int _getpid(void);
int _getpid(void) { return 1; }

extern char __heap_start[], __heap_end[]; /* the linker script's */

void *_sbrk(ptrdiff_t increment);
void *_sbrk(ptrdiff_t increment)
{
    static char *brk = __heap_start;
    if (increment > __heap_end - brk) {
        errno = ENOMEM;
        return (void *)-1;
    }
    char *old = brk;
    brk += increment;
    return old;
}
