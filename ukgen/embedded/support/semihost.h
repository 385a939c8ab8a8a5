/* ARM semihosting (bkpt 0xAB) output and exit, for test images run on QEMU. */
#ifndef UKGEN_SEMIHOST_H
#define UKGEN_SEMIHOST_H

/* Write a NUL-terminated string to the host console (SYS_WRITE0). */
void semihost_write0(const char *s);
/* Terminate the emulation (SYS_EXIT): status 0 -> host exit code 0, else 1. */
void semihost_exit(int status);

#endif
