# Build the hdpg C library alone: no Python, OpenMP off unless asked.
#   make                      libhdpg.a
#   make test                 build and run every test_*.c against libhdpg.a
#   make OPENMP=1             with -fopenmp
#   make CC=aarch64-linux-gnu-gcc CFLAGS="-O2"   cross-build
#   make SANITIZE=1 test      AddressSanitizer + UndefinedBehaviorSanitizer
#   make run                  the example runner hdpg_run (from run_hdpg.c)
#   make STATIC=1 CC=aarch64-linux-gnu-gcc run    static runner for qemu-user
#   make -s pendulum-learn SEED=0 STEPS=150000
#                             HDPG learns the C Pendulum-v1 (envs/) with the
#                             firmware loop (hdpg_loop.h): one line per update
#   make -s m4-learn SEED=0 STEPS=150000
#                             the same run on a Cortex-M4 under qemu-system-arm:
#                             the same lines (the image: 256K flash, 128K RAM)
#   make table                regenerate q15_table.c (the cosine table) from
#                             hdpg/q15/formats.py (needs Python and NumPy)
#   make m4 MODEL_C=policy.c  bare-metal Cortex-M4 image of an exported model
#                             (hdpg export --format c), sized by arm-none-eabi-size;
#                             M4_FLASH / M4_RAM / M4_STACK: the memory map
#                             (the link fails when the image does not fit)
CC ?= cc
AR ?= ar
CFLAGS ?= -O3
WARN = -std=c99 -Wall -Wextra -Wno-unknown-pragmas -fno-math-errno -fno-trapping-math \
  -Werror=implicit-function-declaration
LDLIBS = -lm
BUILD ?= build

ifeq ($(OPENMP),1)
  CFLAGS += -fopenmp
  LDFLAGS += -fopenmp
endif
ifeq ($(STATIC),1)
  LDFLAGS += -static
endif
ifeq ($(SANITIZE),1)
  CFLAGS += -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g
  LDFLAGS += -fsanitize=address,undefined
endif

# The library: every .c here but the tests and programs -- the float32 kernels
# (act, actor, critic, encode, util), the model runtime (model) and the int16
# kernels (q15: portable C and dispatch, q15_avx2: the AVX2 path, empty off
# x86-64, q15_table: the generated table, q15_train: the critic update).
# setup.py compiles the same list into the Python extensions.
LIB_SRC := $(filter-out test_%.c run_%.c main_%.c,$(wildcard *.c))
LIB_OBJ := $(LIB_SRC:%.c=$(BUILD)/%.o)
TEST_SRC := $(wildcard test_*.c)
TEST_BIN := $(TEST_SRC:%.c=$(BUILD)/%)
HEADERS := $(wildcard *.h)

all: $(BUILD)/libhdpg.a

# What a target was built from, beyond its files' dates: make rebuilds when a
# file is newer than its target, so a variable given on the command line
# (CFLAGS, SANITIZE=1, M4_FLASH, MODEL_C=b.c) or an input older than the target
# (b.c written before the image of a.c) would leave the old build in place.
# A stamp file holds that text -- the variables, the inputs' names and their
# contents' checksums -- and is rewritten only when the text changes (git's
# GIT-CFLAGS), so that the targets that depend on it rebuild exactly then.
# In a recipe: <command writing $@.new>; $(keep_if_same)
keep_if_same = if cmp -s $@.new $@; then rm -f $@.new; else mv -f $@.new $@; fi
stamp = printf '%s\n' $(1) > $@.new; $(keep_if_same)

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/flags.stamp: FORCE | $(BUILD)
	@$(call stamp,'$(CC) $(WARN) $(CFLAGS)' '$(LDFLAGS) $(LDLIBS)' '$(AR)')

$(BUILD)/%.o: %.c $(HEADERS) $(BUILD)/flags.stamp | $(BUILD)
	$(CC) $(WARN) $(CFLAGS) -c $< -o $@

$(BUILD)/libhdpg.a: $(LIB_OBJ)
	$(AR) rcs $@ $^

$(BUILD)/test_%: test_%.c $(BUILD)/libhdpg.a $(HEADERS) $(BUILD)/flags.stamp
	$(CC) $(WARN) $(CFLAGS) $< $(BUILD)/libhdpg.a $(LDFLAGS) $(LDLIBS) -o $@

$(BUILD)/hdpg_run: run_hdpg.c $(BUILD)/libhdpg.a $(HEADERS) $(BUILD)/flags.stamp
	$(CC) $(WARN) $(CFLAGS) $< $(BUILD)/libhdpg.a $(LDFLAGS) $(LDLIBS) -o $@

run: $(BUILD)/hdpg_run

# ---- learning with no Python: the loop on the C Pendulum (envs/ is outside
# the library's glob; its programs link libhdpg.a).
ENV_HEADERS := $(wildcard envs/*.h)
SEED ?= 0
STEPS ?= 150000
PRECISION ?= float32

ENV_LEARN_SRC = envs/pendulum_learn.c envs/pendulum.c

$(BUILD)/pendulum_learn: envs/main_pendulum_learn.c $(ENV_LEARN_SRC) $(BUILD)/libhdpg.a $(HEADERS) $(ENV_HEADERS) $(BUILD)/flags.stamp
	$(CC) $(WARN) $(CFLAGS) envs/main_pendulum_learn.c $(ENV_LEARN_SRC) $(BUILD)/libhdpg.a $(LDFLAGS) $(LDLIBS) -o $@

# OUT=FILE (a path from csrc/, or absolute): the learned policy's model blob, too.
pendulum-learn: $(BUILD)/pendulum_learn
	@$< $(SEED) $(STEPS) $(PRECISION) $(OUT)

test: $(TEST_BIN)
	@set -e; for t in $(TEST_BIN); do echo "== $$t"; $$t; done

# ---- bare-metal Cortex-M4 (no OS): the library with -Os, float32 compiled
# out of the model loader, the int16 table without its int32 copy, unused
# code dropped by --gc-sections; the model in flash as a const array.
M4_CC ?= arm-none-eabi-gcc
M4_SIZE ?= arm-none-eabi-size
M4_CFLAGS = -std=c99 -Wall -Wextra -Wno-unknown-pragmas -fno-math-errno -fno-trapping-math \
  -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -Os \
  -ffunction-sections -fdata-sections -fcallgraph-info=su \
  -DHDPG_Q15_COMPACT -DHDPG_MODEL_NO_F32 -I.
M4_FLASH ?= 64K
M4_RAM ?= 4K
M4_STACK ?= 1536
M4_DIMS ?= -DOBS_DIM=17 -DACT_DIM=6
M4 = $(BUILD)/m4

# The linker script of a Cortex-M image (flash, RAM, the stack's bytes, and
# where the flash starts: the STM32's 0x08000000 unless given):
# $(call m4_ld,FLASH,RAM,STACK[,FLASH_ORIGIN]) > file.
m4_ld = printf '%s\n' 'MEMORY {' \
	  '  FLASH (rx) : ORIGIN = $(or $(4),0x08000000), LENGTH = $(1)' \
	  '  RAM (rwx) : ORIGIN = 0x20000000, LENGTH = $(2)' '}' \
	  'ENTRY(Reset_Handler)' 'SECTIONS {' \
	  '  .text : { KEEP(*(.isr_vector)) *(.text*) *(.rodata*) . = ALIGN(8); } > FLASH' \
	  '  .ARM.exidx : { *(.ARM.exidx*) } > FLASH' \
	  '  _sidata = LOADADDR(.data);' \
	  '  .data : { . = ALIGN(4); _sdata = .; *(.data*) . = ALIGN(4); _edata = .; } > RAM AT > FLASH' \
	  '  .bss (NOLOAD) : { . = ALIGN(4); _sbss = .; *(.bss*) *(COMMON) . = ALIGN(4); _ebss = .; } > RAM' \
	  '  .stack (NOLOAD) : { . = ALIGN(8); . = . + $(3); _estack = .; } > RAM' \
	  '}'

$(M4):
	mkdir -p $(M4)

$(M4)/flags.stamp: FORCE | $(M4)
	@$(call stamp,'$(M4_CC) $(M4_CFLAGS)' '$(AR)')

$(M4)/%.o: %.c $(HEADERS) $(M4)/flags.stamp | $(M4)
	$(M4_CC) $(M4_CFLAGS) -c $< -o $@

$(M4)/libhdpg_m4.a: $(LIB_SRC:%.c=$(M4)/%.o)
	$(AR) rcs $@ $^

$(M4)/cortex_m4.ld: FORCE | $(M4)
	@$(call m4_ld,$(M4_FLASH),$(M4_RAM),$(M4_STACK)) > $@.new; $(keep_if_same)

# MODEL_C and OBS are paths as the user gave them: relative to the folder make
# was started in ($(PWD), which `make -C csrc` leaves unchanged), or absolute.
user_path = $(if $(filter /%,$(1)),$(1),$(abspath $(PWD)/$(1)))
MODEL_SRC = $(if $(MODEL_C),$(call user_path,$(MODEL_C)))
OBS_FILE = $(if $(OBS),$(call user_path,$(OBS)))
# An image's model: its path, its checksum, the model's dimensions. (OBS is read
# when the image runs, not built in.)
model_stamp = $(call stamp,'MODEL_C=$(MODEL_SRC)' "$$(if test -f '$(MODEL_SRC)'; then cksum < '$(MODEL_SRC)'; fi)" '$(M4_DIMS)')

$(M4)/model.stamp: FORCE | $(M4)
	@$(model_stamp)

$(M4)/hdpg_m4.elf: embed/main_m4.c embed/m4_startup.h $(M4)/libhdpg_m4.a $(M4)/cortex_m4.ld $(MODEL_SRC) $(M4)/model.stamp $(HEADERS)
	@test -n "$(MODEL_C)" || { echo "make m4: set MODEL_C=<hdpg export --format c output>"; exit 2; }
	$(M4_CC) $(M4_CFLAGS) $(M4_DIMS) -c embed/main_m4.c -o $(M4)/main_m4.o
	$(M4_CC) $(M4_CFLAGS) -c $(MODEL_SRC) -o $(M4)/model_data.o
	$(M4_CC) $(M4_CFLAGS) -nostartfiles --specs=nano.specs -T $(M4)/cortex_m4.ld \
	  -Wl,--gc-sections -Wl,-Map=$(M4)/hdpg_m4.map \
	  $(M4)/main_m4.o $(M4)/model_data.o $(M4)/libhdpg_m4.a -lm -o $@
	$(M4_SIZE) -A $@

m4: $(M4)/hdpg_m4.elf

# ---- the same library on an emulated Cortex-M4 (qemu-system-arm's
# netduinoplus2: an STM32F405, 1 MB flash at 0x08000000, 128 KB RAM at
# 0x20000000), reading observations from OBS and printing actions through
# semihosting (newlib's rdimon): `make -s -C csrc m4-run MODEL_C=... OBS=...`
# prints exactly one action line per observation line and nothing else.
M4_RUN = $(BUILD)/m4-run
QEMU_ARM ?= qemu-system-arm
QEMU_M4 = $(QEMU_ARM) -M netduinoplus2 -nographic -monitor none -serial none \
  -semihosting-config enable=on,target=native

$(M4_RUN):
	mkdir -p $(M4_RUN)

$(M4_RUN)/model.stamp: FORCE | $(M4_RUN)
	@$(model_stamp)

$(M4_RUN)/m4_run.ld: Makefile | $(M4_RUN)
	printf '%s\n' 'MEMORY {' \
	  '  FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 1024K' \
	  '  RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 128K' '}' \
	  'ENTRY(Reset_Handler)' 'SECTIONS {' \
	  '  .text : { KEEP(*(.isr_vector)) *(.text*) *(.rodata*) . = ALIGN(8); } > FLASH' \
	  '  .ARM.exidx : { *(.ARM.exidx*) } > FLASH' \
	  '  _sidata = LOADADDR(.data);' \
	  '  .data : { . = ALIGN(4); _sdata = .; *(.data*) . = ALIGN(4); _edata = .; } > RAM AT > FLASH' \
	  '  .bss (NOLOAD) : { . = ALIGN(4); _sbss = .; __bss_start__ = .; *(.bss*) *(COMMON) . = ALIGN(4); _ebss = .; __bss_end__ = .; } > RAM' \
	  '  end = .; _end = .;' \
	  '  _estack = ORIGIN(RAM) + LENGTH(RAM);' \
	  '}' > $@

$(M4_RUN)/hdpg_m4_run.elf: embed/main_m4_run.c embed/m4_startup.h $(M4)/libhdpg_m4.a $(M4_RUN)/m4_run.ld $(MODEL_SRC) $(M4_RUN)/model.stamp $(HEADERS)
	@test -n "$(MODEL_C)" || { echo "make m4-run: set MODEL_C=<hdpg export --format c output>"; exit 2; }
	$(M4_CC) $(M4_CFLAGS) $(M4_DIMS) -c embed/main_m4_run.c -o $(M4_RUN)/main_m4_run.o
	$(M4_CC) $(M4_CFLAGS) -c $(MODEL_SRC) -o $(M4_RUN)/model_data.o
	$(M4_CC) $(M4_CFLAGS) -nostartfiles --specs=nano.specs --specs=rdimon.specs \
	  -u _printf_float -T $(M4_RUN)/m4_run.ld -Wl,--gc-sections \
	  $(M4_RUN)/main_m4_run.o $(M4_RUN)/model_data.o $(M4)/libhdpg_m4.a -lm -lrdimon -o $@

m4-run: $(M4_RUN)/hdpg_m4_run.elf
	@test -n "$(OBS)" || { echo "make m4-run: set OBS=<a file of observations, one per line>"; exit 2; }
	@$(QEMU_M4) -kernel $< < $(OBS_FILE)

# ---- learning on the Cortex-M4: the run of envs/pendulum_learn.h (the same code
# as pendulum-learn) in a bare-metal image for the netduinoplus2 memory map cut
# to the issue's budget -- 256 KB of flash, 128 KB of RAM with M4_LEARN_STACK of
# it reserved for the stack (12K: above the deepest chain GCC's call graph shows,
# with the actor's mean pass cut to blocks of 8 samples x 128 columns, which
# changes no sum; tests/test_m4_learn.py checks the reserve; the link fails when
# data + bss + stack do not fit),
# no heap -- run under qemu-system-arm: `make -s -C csrc m4-learn SEED=0
# STEPS=150000` prints pendulum-learn's lines and nothing else. The library is
# compiled -O2 here (training is time-bound; the act images are -Os, size-bound).
# The sizes go to $(M4_LEARN)/size.txt (arm-none-eabi-size -A), not to stdout.
#
# PRECISION=int16: the int16 learner (D = 300) in its own folder, m4-learn-int16,
# in the issue's budget for it: 128 KB of flash, 64 KB of RAM with M4_LEARN_STACK
# of it the stack's. Its batch is re-encoded one row at a time, so the mean pass
# takes one sample per block and m <= 8 (the same sums, a smaller stack).
ifeq ($(PRECISION),int16)
M4_LEARN = $(BUILD)/m4-learn-int16
M4_LEARN_CFLAGS = $(filter-out -Os,$(M4_CFLAGS)) -O2 -DHDPG_MEAN_ROWS=1 -DHDPG_MEAN_CHUNK=64 \
  -DHDPG_MAX_ACT=8 -DHDPG_LEARN_INT16
M4_LEARN_FLASH ?= 128K
M4_LEARN_RAM ?= 64K
M4_LEARN_STACK ?= 6400
else
M4_LEARN = $(BUILD)/m4-learn
M4_LEARN_CFLAGS = $(filter-out -Os,$(M4_CFLAGS)) -O2 -DHDPG_MEAN_ROWS=8 -DHDPG_MEAN_CHUNK=128
M4_LEARN_FLASH ?= 256K
M4_LEARN_RAM ?= 128K
M4_LEARN_STACK ?= 12288
endif
M4_LEARN_ELF = $(M4_LEARN)/hdpg_m4_learn_s$(SEED)_n$(STEPS).elf

# $(call learn_image,CORE,DIR,CFLAGS,FLASH_ORIGIN): the rules of one learning image,
# DIR/hdpg_CORE_learn_s$(SEED)_n$(STEPS).elf -- the library, envs/ and
# embed/main_m4_learn.c built with CFLAGS (a stamp of them in DIR), linked in the
# learning budget (M4_LEARN_FLASH, _RAM, _STACK) with the flash at FLASH_ORIGIN
# (empty: the STM32's), its sizes in DIR/size.txt. The M4 image below, the M3's after.
define learn_image
$(2) $(2)/envs:
	mkdir -p $$@

$(2)/flags.stamp: FORCE | $(2)
	@$$(call stamp,'$$(M4_CC) $(3)' '$$(AR)')

$(2)/%.o: %.c $$(HEADERS) $$(ENV_HEADERS) $(2)/flags.stamp | $(2) $(2)/envs
	$$(M4_CC) $(3) -c $$< -o $$@

$(2)/libhdpg_$(1)_learn.a: $$(LIB_SRC:%.c=$(2)/%.o)
	$$(AR) rcs $$@ $$^

$(2)/$(1)_learn.ld: FORCE | $(2)
	@$$(call m4_ld,$$(M4_LEARN_FLASH),$$(M4_LEARN_RAM),$$(M4_LEARN_STACK),$(4)) > $$@.new; $$(keep_if_same)

$(2)/hdpg_$(1)_learn_s$$(SEED)_n$$(STEPS).elf: embed/main_m4_learn.c embed/m4_startup.h $(2)/envs/pendulum_learn.o $(2)/envs/pendulum.o $(2)/libhdpg_$(1)_learn.a $(2)/$(1)_learn.ld $$(HEADERS) $$(ENV_HEADERS)
	$$(M4_CC) $(3) -DSEED=$$(SEED) -DSTEPS=$$(STEPS) -c embed/main_m4_learn.c \
	  -o $(2)/main_$(1)_learn_s$$(SEED)_n$$(STEPS).o
	$$(M4_CC) $(3) -nostartfiles --specs=nano.specs -T $(2)/$(1)_learn.ld \
	  -Wl,--gc-sections -Wl,-Map=$(2)/hdpg_$(1)_learn.map \
	  $(2)/main_$(1)_learn_s$$(SEED)_n$$(STEPS).o $(2)/envs/pendulum_learn.o \
	  $(2)/envs/pendulum.o $(2)/libhdpg_$(1)_learn.a -lm -o $$@
	$$(M4_SIZE) -A $$@ > $(2)/size.txt
endef

$(eval $(call learn_image,m4,$(M4_LEARN),$(M4_LEARN_CFLAGS),))

m4-learn-elf: $(M4_LEARN_ELF)

# OUT=FILE: the board writes its model blob there through semihosting (the host's bytes).
m4-learn: $(M4_LEARN_ELF)
	@$(QEMU_M4) -kernel $< $(if $(OUT),-append $(OUT))

# ---- learning on a Cortex-M3, a core with no FPU: the same run (the same
# sources, the M4's learning flags but for the core) built for -mcpu=cortex-m3
# -mfloat-abi=soft, so every float and double operation left in the learner is
# a libgcc soft-float call, and run on qemu-system-arm's mps2-an385 (ARM's
# MPS2 board with the AN385 Cortex-M3 FPGA image: code memory at 0, RAM at
# 0x20000000). `make -s -C csrc m3-learn PRECISION=int16 SEED=S STEPS=N`
# prints pendulum-learn's lines, within the same budgets as the M4's images.
M3_ARCH = -mcpu=cortex-m3 -mthumb -mfloat-abi=soft
M3_LEARN = $(subst /m4-learn,/m3-learn,$(M4_LEARN))
M3_LEARN_CFLAGS = $(M3_ARCH) $(filter-out -mcpu=% -mthumb -mfloat-abi=% -mfpu=%,$(M4_LEARN_CFLAGS))
M3_LEARN_ELF = $(M3_LEARN)/hdpg_m3_learn_s$(SEED)_n$(STEPS).elf
QEMU_M3 = $(QEMU_ARM) -M mps2-an385 -nographic -monitor none -serial none \
  -semihosting-config enable=on,target=native

$(eval $(call learn_image,m3,$(M3_LEARN),$(M3_LEARN_CFLAGS),0x00000000))

m3-learn-elf: $(M3_LEARN_ELF)

m3-learn: $(M3_LEARN_ELF)
	@$(QEMU_M3) -kernel $< $(if $(OUT),-append $(OUT))

PYTHON ?= python3
table:
	cd .. && $(PYTHON) -m hdpg.q15.formats > csrc/q15_table.c.tmp && mv csrc/q15_table.c.tmp csrc/q15_table.c

clean:
	rm -rf $(BUILD)

.PHONY: all run test clean m4 m4-run table pendulum-learn m4-learn m4-learn-elf m3-learn \
  m3-learn-elf FORCE
FORCE:
