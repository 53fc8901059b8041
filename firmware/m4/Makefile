# Bare-metal Cortex-M4F (STM32F405) build of firmware/core plus the bench
# entry points, with the Crazyflie firmware's code-generation flags.
# `make m4` from the repo root runs this. Output in build/.
#
#   make            ELF, size report, stack report (fails over STACK_LIMIT)
#   make elf        the bench ELF only (build/safeyaw_m4.elf, for the emulator)
#   make clean

CORE    := ../core
BUILD   := build
ELF     := $(BUILD)/safeyaw_m4.elf
include ../flags.mk
STACK_ELF := $(BUILD)/stack_check.elf

CROSS   ?= arm-none-eabi-
CC      := $(CROSS)gcc
SIZE    := $(CROSS)size
OBJDUMP := $(CROSS)objdump
PYTHON  ?= python3
STACK_LIMIT ?= 512

# The firmware's code-generation flags (crazyflie-firmware's, for the STM32F405;
# its language mode and the core's FP flags are in ../flags.mk) ...
FW_FLAGS := -Os -Werror -Wall -Wdouble-promotion -fno-math-errno -ffunction-sections \
            -fdata-sections -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
# ... plus language, extra warnings, debug info and per-function stack data
# (.su) with the call graph (.ci) for the stack report.
CFLAGS  := $(FW_FLAGS) -std=c99 -Wextra -Wfloat-conversion -g \
           -fstack-usage -fcallgraph-info=su -MMD -MP -I$(CORE)/include
LDFLAGS := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard \
           -nostartfiles --specs=nano.specs --specs=nosys.specs \
           -Wl,-T,stm32f405.ld -Wl,--no-warn-rwx-segments
LDLIBS  := -lm

# Every core source, whatever modules exist today.
CORE_SRC := $(sort $(wildcard $(CORE)/src/*.c))
M4_SRC   := startup.c main.c bench.c $(EXTRA_SRC)
CORE_OBJ := $(patsubst $(CORE)/src/%.c,$(BUILD)/core/%.o,$(CORE_SRC))
M4_OBJ   := $(patsubst %.c,$(BUILD)/m4/%.o,$(notdir $(M4_SRC)))
HEADERS  := $(sort $(wildcard $(CORE)/include/safeyaw/*.h))

vpath %.c $(sort $(dir $(M4_SRC)))

.PHONY: all elf elf-fw size stack clean

all: size stack

elf: $(ELF)

$(BUILD)/core/%.o: $(CORE)/src/%.c
	@mkdir -p $(@D)
	$(CC) $(CFLAGS) -c $< -o $@

$(BUILD)/m4/%.o: %.c
	@mkdir -p $(@D)
	$(CC) $(CFLAGS) -c $< -o $@

$(ELF): $(CORE_OBJ) $(M4_OBJ) stm32f405.ld
	$(CC) $(LDFLAGS) -Wl,--gc-sections -Wl,-Map=$(BUILD)/safeyaw_m4.map -o $@ \
	    $(CORE_OBJ) $(M4_OBJ) $(LDLIBS)

# Same objects without --gc-sections: every public entry point and all the
# library code it calls, for the stack analysis of library functions.
$(STACK_ELF): $(CORE_OBJ) $(M4_OBJ) stm32f405.ld
	$(CC) $(LDFLAGS) -o $@ $(CORE_OBJ) $(M4_OBJ) $(LDLIBS)

# The same bench ELF compiled the firmware's way (GNU C11, ../flags.mk) with the core's
# FP flags, and without them (the negative control of tests/test_m4_firmware_flags.py:
# what the app built before the flags were added).
FW_CFLAGS  := $(FW_FLAGS) $(SY_FIRMWARE_LANG) $(SY_CORE_FP_FLAGS) -I$(CORE)/include
FWC_CFLAGS := $(FW_FLAGS) $(SY_FIRMWARE_LANG) -I$(CORE)/include
FW_ELF  := $(BUILD)/fw/safeyaw_m4.elf
FWC_ELF := $(BUILD)/fw-contract/safeyaw_m4.elf
elf-fw: $(FW_ELF) $(FWC_ELF)

$(BUILD)/fw/core/%.o: $(CORE)/src/%.c $(HEADERS) ../flags.mk
	@mkdir -p $(@D)
	$(CC) $(FW_CFLAGS) -c $< -o $@
$(BUILD)/fw/m4/%.o: %.c $(HEADERS) ../flags.mk
	@mkdir -p $(@D)
	$(CC) $(FW_CFLAGS) -c $< -o $@
$(BUILD)/fw-contract/core/%.o: $(CORE)/src/%.c $(HEADERS) ../flags.mk
	@mkdir -p $(@D)
	$(CC) $(FWC_CFLAGS) -c $< -o $@
$(BUILD)/fw-contract/m4/%.o: %.c $(HEADERS) ../flags.mk
	@mkdir -p $(@D)
	$(CC) $(FWC_CFLAGS) -c $< -o $@
fw_objs = $(patsubst $(CORE)/src/%.c,$(BUILD)/$(1)/core/%.o,$(CORE_SRC)) \
          $(patsubst %.c,$(BUILD)/$(1)/m4/%.o,$(notdir $(M4_SRC)))
$(FW_ELF): $(call fw_objs,fw) stm32f405.ld
	$(CC) $(LDFLAGS) -Wl,--gc-sections -o $@ $(filter %.o,$^) $(LDLIBS)
$(FWC_ELF): $(call fw_objs,fw-contract) stm32f405.ld
	$(CC) $(LDFLAGS) -Wl,--gc-sections -o $@ $(filter %.o,$^) $(LDLIBS)

size: $(ELF)
	@echo "== memory use of $(ELF) (STM32F405: flash 1 MB, SRAM 128 KB, CCM 64 KB)"
	@$(SIZE) -A $(ELF) | awk ' \
	    $$1 ~ /^\.(isr_vector|text|ARM\.ex|init_array)/ { flash += $$2 } \
	    $$1 == ".data" { flash += $$2; ram += $$2 } \
	    $$1 == ".bss" { ram += $$2 } \
	    $$1 == ".stack" { ccm += $$2 } \
	    END { printf "flash %7d B (%5.2f %% of 1 MB)   text, rodata, vectors, .data image\n", flash, 100 * flash / 1048576; \
	          printf "SRAM  %7d B (%5.2f %% of 128 KB) .data + .bss (bench buffers, workspace)\n", ram, 100 * ram / 131072; \
	          printf "CCM   %7d B (%5.2f %% of 64 KB)  reserved main stack\n", ccm, 100 * ccm / 65536 }'
	@$(SIZE) -A $(ELF) | awk '$$1 ~ /^\.(isr_vector|text|ARM\.ex|init_array|data|bss|stack)$$/ \
	    { printf "  %-12s %7d B at 0x%08x\n", $$1, $$2, $$3 }'
	@echo "== core objects (before --gc-sections):"
	@$(SIZE) -B -t $(CORE_OBJ) | sed 's|$(BUILD)/core/||'

stack: $(STACK_ELF)
	@$(PYTHON) stack_report.py --limit $(STACK_LIMIT) --objdump $(OBJDUMP) --elf $(STACK_ELF) \
	    --out $(BUILD)/stack_report.txt $(HEADERS) -- $(CORE_OBJ:.o=.ci) $(M4_OBJ:.o=.ci)

clean:
	rm -rf $(BUILD)

-include $(CORE_OBJ:.o=.d) $(M4_OBJ:.o=.d)
