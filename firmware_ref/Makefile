# firmware_ref: the compensator step in C99 (see fc.h). Works with CC=gcc and CC=clang.
#
#   make [BUILD=dir]         libfc.a, libfc.so (tests, ctypes), replay (vector replay / bench)
#   make sanitize            replay_san: UBSan + ASan build of the step and the replay
#   make check-nofloat       fail if fc.o contains floating-point instructions or calls
#   make clean
#   make TARGET=cortex-m4|cortex-m3|cortex-m0plus [BUILD=dir]
#                            Cortex-M (thumb, soft float, same warnings): fc.o, fc_cycle.o
#                            with -fstack-usage / -fcallgraph-info, and the semihosted
#                            replay image replay.elf for its QEMU board (target/README)
ifneq ($(TARGET),)
include target/target.mk
else
CC ?= cc
AR ?= ar
OBJDUMP ?= objdump
NM ?= nm
BUILD ?= build
OPT ?= -O2
WARN := -std=c99 -pedantic -Wall -Wextra -Wconversion -Werror
ALL_CFLAGS = $(WARN) $(OPT) $(CFLAGS)
SAN := -fsanitize=undefined,address -fno-sanitize-recover=all -fno-omit-frame-pointer -g -O1
HDR := fc.h fc_q.h fc_formats.h fc_tables.h
CYC_HDR := fc_cycle.h fc_can.h fc_can_profile.h fc_crc_table.h
# x86 SSE/AVX/x87 arithmetic and conversions (plain moves through xmm are not float math)
FLOAT_OPS := (cvt[a-z0-9]*|(v?(add|sub|mul|div|sqrt|min|max|u?comi|round)[sp][sd])|vfn?m(add|sub)[0-9a-z]*|f(ld|st|ild|ist|add|sub|mul|div|sqrt|cos|sin)[a-z]*)

.PHONY: all lib so replay sanitize check-nofloat clean

all: lib so replay $(BUILD)/cycle_replay
lib: $(BUILD)/libfc.a
so: $(BUILD)/libfc.so
replay: $(BUILD)/replay
sanitize: $(BUILD)/replay_san $(BUILD)/cycle_replay_san

$(BUILD):
	mkdir -p $@

$(BUILD)/fc.o: fc.c $(HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c fc.c -o $@

$(BUILD)/fc_pic.o: fc.c $(HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -fPIC -c fc.c -o $@

$(BUILD)/fc_export_pic.o: fc_export.c $(HDR) $(CYC_HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -fPIC -c fc_export.c -o $@

# the frame layer: cantools' pack / unpack and the cyclic entry
$(BUILD)/%.o: %.c $(HDR) $(CYC_HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

$(BUILD)/%_pic.o: %.c $(HDR) $(CYC_HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -fPIC -c $< -o $@

$(BUILD)/libfc.a: $(BUILD)/fc.o $(BUILD)/fc_cycle.o $(BUILD)/fc_can.o
	$(AR) rcs $@ $^

$(BUILD)/libfc.so: $(BUILD)/fc_pic.o $(BUILD)/fc_cycle_pic.o $(BUILD)/fc_can_pic.o \
		$(BUILD)/fc_export_pic.o
	$(CC) -shared -o $@ $^

$(BUILD)/replay: replay.c replay_io.c replay_io.h fc.h $(BUILD)/libfc.a
	$(CC) $(ALL_CFLAGS) replay.c replay_io.c $(BUILD)/libfc.a -o $@

$(BUILD)/replay_san: replay.c replay_io.c replay_io.h fc.c $(HDR) | $(BUILD)
	$(CC) $(WARN) $(SAN) replay.c replay_io.c fc.c -o $@

CYC_SRC := cycle_replay.c cycle_io.c replay_io.c fc_cycle.c fc_can.c fc.c
$(BUILD)/cycle_replay: $(CYC_SRC) cycle_io.h replay_io.h $(HDR) $(CYC_HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) $(CYC_SRC) -o $@

$(BUILD)/cycle_replay_san: $(CYC_SRC) cycle_io.h replay_io.h $(HDR) $(CYC_HDR) | $(BUILD)
	$(CC) $(WARN) $(SAN) $(CYC_SRC) -o $@

check-nofloat: $(BUILD)/fc.o $(BUILD)/fc_cycle.o $(BUILD)/fc_can.o
	@if $(OBJDUMP) -d --no-show-raw-insn $< | awk '{print $$2}' | grep -Ewq '$(FLOAT_OPS)'; then \
		echo "check-nofloat: floating-point instructions in $<:"; \
		$(OBJDUMP) -d --no-show-raw-insn $< | grep -Ew '$(FLOAT_OPS)'; exit 1; fi
	@if [ -n "$$($(NM) -u $<)" ]; then \
		echo "check-nofloat: $< calls out (soft-float or libm?):"; $(NM) -u $<; exit 1; fi
	@echo "check-nofloat: $< has no floating-point instructions and no external calls"
	@for o in $(BUILD)/fc_cycle.o $(BUILD)/fc_can.o; do \
		if $(OBJDUMP) -d --no-show-raw-insn $$o | awk '{print $$2}' | grep -Ewq '$(FLOAT_OPS)'; then \
			echo "check-nofloat: floating-point instructions in $$o"; exit 1; fi; done
	@echo "check-nofloat: fc_cycle.o, fc_can.o have no floating-point instructions"

clean:
	rm -rf $(BUILD)
endif
