# target.mk: the Cortex-M builds of firmware_ref (included by the Makefile when TARGET is
# set). One board per core, as qemu-system-arm offers them:
#   cortex-m4      -M mps2-an386  (ARMv7E-M, DSP: SMLAL, ...)    mps2_an386.ld
#   cortex-m3      -M mps2-an385  (ARMv7-M, no DSP)              mps2_an385.ld
#   cortex-m0plus  -M microbit    (ARMv6-M; QEMU's M0, same ISA)  microbit.ld
# Products in $(BUILD) (default build/$(TARGET)): fc.o, fc_cycle.o, fc_can.o (+ .su, .ci:
# stack use and call graph per function), replay.elf (semihosted replay of the step's and
# the cycle's golden vectors), replay.map.
TARGET_CC ?= arm-none-eabi-gcc
TARGET_SIZE ?= arm-none-eabi-size
BOARD_cortex-m4 := mps2_an386
BOARD_cortex-m3 := mps2_an385
BOARD_cortex-m0plus := microbit
BOARD := $(BOARD_$(TARGET))
ifeq ($(BOARD),)
$(error TARGET=$(TARGET): expected cortex-m4, cortex-m3 or cortex-m0plus)
endif
BUILD := build/$(TARGET)
CC := $(TARGET_CC)
OPT ?= -O2
WARN := -std=c99 -pedantic -Wall -Wextra -Wconversion -Werror
ARCH := -mcpu=$(TARGET) -mthumb -mfloat-abi=soft
FW_CFLAGS = $(WARN) $(OPT) $(ARCH) -ffunction-sections -fdata-sections $(CFLAGS)
# the shipped objects: stack use and call graph per function for the footprint check
SU_FLAGS := -fstack-usage -fcallgraph-info=su
HDR := fc.h fc_q.h fc_formats.h fc_tables.h
CYC_HDR := fc_cycle.h fc_can.h fc_can_profile.h fc_crc_table.h
# the replay's own code (stdio over semihosting): C99 + the asm of the counters
APP_CFLAGS = $(filter-out -pedantic,$(FW_CFLAGS)) -Itarget -I.
LDFLAGS_T := -nostartfiles -Ltarget -T$(BOARD).ld -Wl,--gc-sections \
	-Wl,-Map=$(BUILD)/replay.map --specs=rdimon.specs

.PHONY: all target-objs clean

all: $(BUILD)/replay.elf

$(BUILD):
	mkdir -p $@

# the shipped objects: the step, the cyclic entry, cantools' pack / unpack
$(BUILD)/fc.o $(BUILD)/fc_cycle.o $(BUILD)/fc_can.o: $(BUILD)/%.o: %.c $(HDR) $(CYC_HDR) | $(BUILD)
	cd $(BUILD) && $(CC) $(FW_CFLAGS) $(SU_FLAGS) -I$(CURDIR) -c $(CURDIR)/$< -o $*.o

$(BUILD)/%.o: target/%.c target/semihost.h | $(BUILD)
	$(CC) $(APP_CFLAGS) -c $< -o $@

$(BUILD)/replay_io.o: replay_io.c replay_io.h $(HDR) | $(BUILD)
	$(CC) $(FW_CFLAGS) -c $< -o $@

# the frame replay (its reference callback's stack use is part of the cycle's chain)
$(BUILD)/cycle_io.o: cycle_io.c cycle_io.h replay_io.h $(HDR) $(CYC_HDR) | $(BUILD)
	cd $(BUILD) && $(CC) $(FW_CFLAGS) $(SU_FLAGS) -I$(CURDIR) -c $(CURDIR)/$< -o cycle_io.o

$(BUILD)/replay.elf: $(BUILD)/startup.o $(BUILD)/replay_target.o $(BUILD)/replay_io.o \
		$(BUILD)/cycle_io.o $(BUILD)/fc.o $(BUILD)/fc_cycle.o $(BUILD)/fc_can.o \
		target/$(BOARD).ld target/common.ld
	$(CC) $(ARCH) $(LDFLAGS_T) $(filter %.o,$^) -o $@

clean:
	rm -rf $(BUILD)
