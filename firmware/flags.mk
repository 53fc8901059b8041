# Compiler flags of the flown build, written down once. Included by firmware/m4/Makefile;
# firmware/app/src/Kbuild adds SY_CORE_FP_FLAGS to the core's objects (and
# tests/test_m4_firmware_flags.py checks that it does).
#
# crazyflie-firmware compiles app code as GNU C11 (-std=gnu11) at -Os with the
# code-generation flags of firmware/m4/Makefile's FW_FLAGS. In GNU mode GCC contracts
# a * b + c into fused multiply-adds by default (-ffp-contract=fast), which rounds once
# where ISO C rounds twice: the core would then compute other floats on the vehicle than
# in the host build, the tests and the cycle bench (ISO C, no contraction). So the core is
# compiled with contraction off wherever it is built.
SY_FIRMWARE_LANG := -std=gnu11
SY_CORE_FP_FLAGS := -ffp-contract=off
