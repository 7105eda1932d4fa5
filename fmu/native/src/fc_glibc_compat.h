/*
 * fc_glibc_compat.h: force-included (-include) first in every file of the linux64 build made
 * with the system compiler against glibc.  It binds the libm functions whose default symbol
 * version glibc raised after 2.17 (exp, exp2, log, log2, pow: GLIBC_2.29; hypot: 2.35; fmod:
 * 2.38) to their original GLIBC_2.2.5 versions, so the FMU loads on glibc 2.17 and later.
 * On x86_64 the old and the new versions compute with the same code (the old ones only add
 * the SVID error handling, which never changes a finite result), so the numbers are the same.
 * fogcompass checks every built binary's symbol versions (fogcompass.fmu.native.binfmt).
 */
#ifndef FC_GLIBC_COMPAT_H
#define FC_GLIBC_COMPAT_H
#if defined(__x86_64__) && defined(__linux__)
__asm__(".symver exp,exp@GLIBC_2.2.5");
__asm__(".symver exp2,exp2@GLIBC_2.2.5");
__asm__(".symver log,log@GLIBC_2.2.5");
__asm__(".symver log2,log2@GLIBC_2.2.5");
__asm__(".symver pow,pow@GLIBC_2.2.5");
__asm__(".symver hypot,hypot@GLIBC_2.2.5");
__asm__(".symver fmod,fmod@GLIBC_2.2.5");
#endif
#endif
