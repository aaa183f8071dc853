# simavr harness for the fire table firmware. Debian: apt-get install -y simavr libsimavr-dev libelf-dev
#   make          build/harness
#   make run      build the firmware too and run it (type commands; see harness.c)

CC      ?= cc
BUILD   ?= build
FIRMWARE_DIR := ../firmware
SIMAVR_CFLAGS := $(shell pkg-config --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
SIMAVR_LIBS   := $(shell pkg-config --libs simavr 2>/dev/null || echo -lsimavr)
# uart_pty lives in libsimavrparts. Its static archive pulls in uart_pty alone; the shared library
# would also drag in the OpenGL parts (libGL) for nothing.
PARTS_A := $(firstword $(wildcard /usr/lib/*/libsimavrparts.a /usr/lib/libsimavrparts.a))
PARTS   := $(if $(PARTS_A),$(PARTS_A),-lsimavrparts)
CFLAGS  ?= -O2 -g
CFLAGS  += -std=gnu11 -Wall -Wextra $(SIMAVR_CFLAGS)
LDLIBS  := $(PARTS) $(SIMAVR_LIBS) -lelf -lutil -lpthread

.PHONY: all run clean check-headers
all: $(BUILD)/harness

check-headers:
	@test -f /usr/include/simavr/sim_avr.h || { echo "simavr headers missing: apt-get install libsimavr-dev simavr" >&2; exit 1; }
	@test -f /usr/include/simavr/parts/uart_pty.h || { echo "simavr parts headers missing: apt-get install libsimavr-dev" >&2; exit 1; }
	@test -f /usr/include/libelf.h || test -f /usr/include/gelf.h || { echo "libelf headers missing: apt-get install libelf-dev" >&2; exit 1; }

$(BUILD)/harness: harness.c | check-headers
	@mkdir -p $(@D)
	$(CC) $(CFLAGS) -o $@ $< $(LDLIBS)

run: $(BUILD)/harness
	$(MAKE) -C $(FIRMWARE_DIR)
	$(BUILD)/harness $(FIRMWARE_DIR)/build/fire_table.elf

clean:
	rm -rf $(BUILD)
