# The generated controllers on a Cortex-M4F under QEMU, against Python.
#
#   make -C examples/embedded qemu DESIGN=path/to/design.h5     (from the repository root)
#   make qemu DESIGN=/abs/path/design.h5                           (here)
#
# Steps: maglevctl codegen (needs a passing certificate beside the design, or
# CODEGEN_FLAGS=--uncertified) -> check.py prepare (a recorded closed-loop run) ->
# arm-none-eabi-gcc (one object per controller) -> qemu-system-arm
# (mps2-an386, semihosting) -> check.py compare (exit 1 on any mismatch) ->
# check.py report (flash, RAM, floating-point operations: BUILD/resources.md).
# Debian packages: gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm.
# BUILD_SYSTEM=cmake compiles and links with CMake instead (CMakeLists.txt here, the
# generated controllers through the CMakeLists.txt codegen writes; Debian's cmake).

HERE := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
VENV_BIN := $(abspath $(HERE)../../../.venv/bin)

DESIGN        ?= design.h5
BUILD         ?= build
GEN           ?= $(BUILD)/generated
# The repository's virtual environment (make venv) when there is one.
MAGLEVCTL     ?= $(if $(wildcard $(VENV_BIN)/maglevctl),$(VENV_BIN)/maglevctl,maglevctl)
PYTHON        ?= $(if $(wildcard $(VENV_BIN)/python),$(VENV_BIN)/python,python3)
CODEGEN_FLAGS ?=
QEMU          ?= qemu-system-arm
QEMU_TIMEOUT  ?= 60
CROSS         ?= arm-none-eabi-
BUILD_SYSTEM  ?= make
CC            := $(CROSS)gcc
SIZE          := $(CROSS)size

# Cortex-M4F: thumb, single-precision FPU, hard-float calling convention.
ARCH    := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
WARN    := -std=c99 -Wall -Wextra -Werror -pedantic -Wdouble-promotion -Wfloat-conversion
CFLAGS  := $(ARCH) $(WARN) -O2 -ffunction-sections -fdata-sections -fstack-usage -I$(HERE) -I$(GEN) -I$(BUILD)
# Own start-up code; from newlib only what gcc itself calls (memcpy, memset for the
# start-up copy and zeroing), from libgcc the soft double routines of the remote step.
# No libm and no system calls: an allocation would fail to link (no _sbrk).
LDFLAGS := $(ARCH) -nostdlib -nostartfiles -Wl,--gc-sections -T $(HERE)link.ld -Wl,-Map=$(BUILD)/program.map

.PHONY: qemu build run compare report clean

qemu: compare report

-include $(BUILD)/units.mk

$(GEN)/float_safety.json: $(DESIGN)
	$(MAGLEVCTL) codegen $(DESIGN) --target c -o $(GEN) $(CODEGEN_FLAGS)

$(BUILD)/units.mk $(BUILD)/record.h $(BUILD)/units.h: $(GEN)/float_safety.json $(HERE)check.py
	$(PYTHON) $(HERE)check.py prepare $(DESIGN) $(GEN) $(BUILD)

unit_name = $(word 1,$(subst :, ,$(1)))
unit_form = $(word 2,$(subst :, ,$(1)))
unit_act  = $(word 3,$(subst :, ,$(1)))
LOCAL_OBJS := $(foreach u,$(LOCAL_UNITS),$(BUILD)/$(call unit_name,$(u)).o)
HEADERS    := $(wildcard $(GEN)/*.h) $(HERE)unit.h

define local_rule
$(BUILD)/$(call unit_name,$(1)).o: $(HERE)unit_local.c $(HEADERS) $(BUILD)/units.mk
	$(CC) $(CFLAGS) -DPREFIX=$(PREFIX) -DUNIT=$(call unit_name,$(1)) -DFORM=$(call unit_form,$(1)) \
		-DACT=$(call unit_act,$(1)) -c $$< -o $$@
endef
$(foreach u,$(LOCAL_UNITS),$(eval $(call local_rule,$(u))))

$(BUILD)/ctl_remote.o: $(HERE)unit_remote.c $(HEADERS) $(BUILD)/units.mk
	$(CC) $(CFLAGS) -DPREFIX=$(PREFIX) -DUNIT=ctl_remote -c $< -o $@

$(BUILD)/ctl_runtime.o: $(HERE)unit_runtime.c $(HEADERS) $(BUILD)/units.mk
	$(CC) $(CFLAGS) -DPREFIX=$(PREFIX) -DUNIT=ctl_runtime -c $< -o $@

$(BUILD)/main.o: $(HERE)main.c $(HERE)semihost.h $(BUILD)/record.h $(BUILD)/units.h
	$(CC) $(CFLAGS) -c $< -o $@

$(BUILD)/startup.o: $(HERE)startup.c $(HERE)semihost.h
	$(CC) $(CFLAGS) -c $< -o $@

ifeq ($(BUILD_SYSTEM),cmake)
$(BUILD)/program.elf: $(BUILD)/units.mk $(BUILD)/record.h $(BUILD)/units.h $(HEADERS) $(wildcard $(HERE)*.c) \
		$(HERE)CMakeLists.txt $(HERE)link.ld $(GEN)/CMakeLists.txt
	cmake -S $(HERE) -B $(BUILD)/cmake -DCMAKE_TOOLCHAIN_FILE=$(HERE)arm-none-eabi.cmake \
		-DMAGLEVCTL_GENERATED=$(abspath $(GEN)) -DQEMU_BUILD=$(abspath $(BUILD)) >/dev/null
	cmake --build $(BUILD)/cmake
	$(SIZE) $@
else
$(BUILD)/program.elf: $(BUILD)/startup.o $(BUILD)/main.o $(LOCAL_OBJS) $(BUILD)/ctl_remote.o $(BUILD)/ctl_runtime.o $(HERE)link.ld
	$(CC) $(LDFLAGS) $(filter %.o,$^) -lc -lgcc -o $@
	$(SIZE) $@
endif

build: $(BUILD)/program.elf

# QEMU exits 0 only when the program ends through semihosting SYS_EXIT with status 0.
# -icount shift=0: the virtual clock advances 1 ns per instruction (main.c's timing).
$(BUILD)/qemu.out: $(BUILD)/program.elf
	rm -f $@.tmp
	timeout $(QEMU_TIMEOUT) $(QEMU) -machine mps2-an386 -cpu cortex-m4 -display none -monitor none -serial null \
		-chardev file,id=semihosting,path=$@.tmp -semihosting-config enable=on,target=native,chardev=semihosting \
		-icount shift=0 -kernel $<
	mv $@.tmp $@

run: $(BUILD)/qemu.out

compare: $(BUILD)/qemu.out
	$(PYTHON) $(HERE)check.py compare $(DESIGN) $(GEN) $(BUILD)

report: $(BUILD)/qemu.out
	$(PYTHON) $(HERE)check.py report $(GEN) $(BUILD)

clean:
	rm -rf $(BUILD)
