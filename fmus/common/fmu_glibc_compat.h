/*
 * Force-included (gcc -include) by fmus/build.py when it builds the binaries: binds the libm
 * functions whose default symbol version is recent to their original x86_64 version, so the FMU
 * loads on older distributions too (FMPy#818: an FMU needing a newer GLIBC than the importer's
 * machine has fails to load).  exp/log/pow got new versions in glibc 2.29 and hypot in 2.35; the
 * old versions are wrappers around the same implementations (checked bit-identical over 2e6
 * random arguments on glibc 2.36).  Compiling sources/ without this header is fine: the binary
 * then just needs the build machine's glibc.
 */
#ifndef FMU_GLIBC_COMPAT_H
#define FMU_GLIBC_COMPAT_H
#include <limits.h> /* defines __GLIBC__ on glibc systems */
#if defined(__GLIBC__) && defined(__x86_64__) && !defined(__clang_analyzer__)
__asm__(".symver exp,exp@GLIBC_2.2.5");
__asm__(".symver log,log@GLIBC_2.2.5");
__asm__(".symver pow,pow@GLIBC_2.2.5");
__asm__(".symver exp2,exp2@GLIBC_2.2.5");
__asm__(".symver log2,log2@GLIBC_2.2.5");
__asm__(".symver hypot,hypot@GLIBC_2.2.5");
#elif defined(__GLIBC__) && defined(__aarch64__) && !defined(__clang_analyzer__)
/* the same on aarch64, whose first glibc (and so the original symbol versions) is 2.17 */
__asm__(".symver exp,exp@GLIBC_2.17");
__asm__(".symver log,log@GLIBC_2.17");
__asm__(".symver pow,pow@GLIBC_2.17");
__asm__(".symver exp2,exp2@GLIBC_2.17");
__asm__(".symver log2,log2@GLIBC_2.17");
__asm__(".symver hypot,hypot@GLIBC_2.17");
#endif
#endif
