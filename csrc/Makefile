# Build the hdpg C library alone: no Python, OpenMP off unless asked.
#   make                      libhdpg.a
#   make test                 build and run every test_*.c against libhdpg.a
#   make OPENMP=1             with -fopenmp
#   make CC=aarch64-linux-gnu-gcc CFLAGS="-O2"   cross-build
#   make SANITIZE=1 test      AddressSanitizer + UndefinedBehaviorSanitizer
#   make run                  the example runner hdpg_run (from run_hdpg.c)
CC ?= cc
AR ?= ar
CFLAGS ?= -O3
WARN = -std=c99 -Wall -Wextra -Wno-unknown-pragmas -fno-math-errno -fno-trapping-math
LDLIBS = -lm
BUILD ?= build

ifeq ($(OPENMP),1)
  CFLAGS += -fopenmp
  LDFLAGS += -fopenmp
endif
ifeq ($(SANITIZE),1)
  CFLAGS += -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g
  LDFLAGS += -fsanitize=address,undefined
endif

LIB_SRC := $(filter-out test_%.c run_%.c main_%.c,$(wildcard *.c))
LIB_OBJ := $(LIB_SRC:%.c=$(BUILD)/%.o)
TEST_SRC := $(wildcard test_*.c)
TEST_BIN := $(TEST_SRC:%.c=$(BUILD)/%)
HEADERS := $(wildcard *.h)

all: $(BUILD)/libhdpg.a

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/%.o: %.c $(HEADERS) | $(BUILD)
	$(CC) $(WARN) $(CFLAGS) -c $< -o $@

$(BUILD)/libhdpg.a: $(LIB_OBJ)
	$(AR) rcs $@ $^

$(BUILD)/test_%: test_%.c $(BUILD)/libhdpg.a $(HEADERS)
	$(CC) $(WARN) $(CFLAGS) $< $(BUILD)/libhdpg.a $(LDFLAGS) $(LDLIBS) -o $@

$(BUILD)/hdpg_run: run_hdpg.c $(BUILD)/libhdpg.a $(HEADERS)
	$(CC) $(WARN) $(CFLAGS) $< $(BUILD)/libhdpg.a $(LDFLAGS) $(LDLIBS) -o $@

run: $(BUILD)/hdpg_run

test: $(TEST_BIN)
	@set -e; for t in $(TEST_BIN); do echo "== $$t"; $$t; done

clean:
	rm -rf $(BUILD)

.PHONY: all run test clean
