# Build the fire table firmware for an Arduino Uno (ATmega328P @ 16 MHz) from Debian packages only:
#   apt-get install -y gcc-avr avr-libc arduino-core-avr
# No Arduino IDE, arduino-mk or downloads. The Arduino core is compiled from its Debian sources.
#
#   make            build/fire_table.elf and build/fire_table.hex
#   make size       flash and RAM use
#   make upload PORT=/dev/ttyACM0   flash a real Uno with avrdude (Debian package avrdude)
#   make clean

SKETCH   := fire_table
MCU      := atmega328p
F_CPU    := 16000000L
ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR    := $(ARDUINO_DIR)/cores/arduino
VARIANT_DIR := $(ARDUINO_DIR)/variants/standard
BUILD    ?= build

CC      := avr-gcc
CXX     := avr-g++
OBJCOPY := avr-objcopy
SIZE    := avr-size
AVRDUDE ?= avrdude
PORT    ?= /dev/ttyACM0

DEFS     := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR
INCLUDES := -I$(CORE_DIR) -I$(VARIANT_DIR) -I$(SKETCH)
COMMON   := -Os -g -ffunction-sections -fdata-sections -MMD -MP $(DEFS) $(INCLUDES)
CFLAGS   := $(COMMON) -std=gnu11
# Debian's gcc-avr 5.4 lacks DECIMAL_DIG, which the core's WString.cpp uses.
CXXFLAGS := $(COMMON) -std=gnu++11 -fpermissive -fno-exceptions -fno-threadsafe-statics \
            -Wno-error=narrowing -DDECIMAL_DIG=__DECIMAL_DIG__
SKETCH_FLAGS := -Wall -Wextra
LDFLAGS  := -mmcu=$(MCU) -Os -Wl,--gc-sections

CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CXX := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CXX) $(CORE_S))
SKETCH_OBJ := $(BUILD)/$(SKETCH).ino.o

.PHONY: all size clean upload check-tools
all: $(BUILD)/$(SKETCH).hex

check-tools:
	@command -v $(CC) >/dev/null || { echo "avr-gcc missing: apt-get install gcc-avr avr-libc" >&2; exit 1; }
	@test -f $(CORE_DIR)/Arduino.h || { echo "Arduino core missing: apt-get install arduino-core-avr" >&2; exit 1; }
	@test -f /usr/lib/avr/include/util/crc16.h || { echo "avr-libc missing: apt-get install avr-libc" >&2; exit 1; }

$(BUILD)/core/%.c.o: $(CORE_DIR)/%.c | check-tools
	@mkdir -p $(@D)
	$(CC) -c $(CFLAGS) -w $< -o $@

$(BUILD)/core/%.cpp.o: $(CORE_DIR)/%.cpp | check-tools
	@mkdir -p $(@D)
	$(CXX) -c $(CXXFLAGS) -w $< -o $@

$(BUILD)/core/%.S.o: $(CORE_DIR)/%.S | check-tools
	@mkdir -p $(@D)
	$(CC) -c -x assembler-with-cpp $(COMMON) $< -o $@

# The sketch is plain C++ (it includes Arduino.h and declares before use), so no .ino preprocessing.
$(SKETCH_OBJ): $(SKETCH)/$(SKETCH).ino | check-tools
	@mkdir -p $(@D)
	$(CXX) -c -x c++ $(CXXFLAGS) $(SKETCH_FLAGS) $< -o $@

$(BUILD)/$(SKETCH).elf: $(SKETCH_OBJ) $(CORE_OBJ)
	$(CC) $(LDFLAGS) -o $@ $^ -lm

$(BUILD)/$(SKETCH).hex: $(BUILD)/$(SKETCH).elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

size: $(BUILD)/$(SKETCH).elf
	$(SIZE) -C --mcu=$(MCU) $<

upload: $(BUILD)/$(SKETCH).hex
	$(AVRDUDE) -p $(MCU) -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)

-include $(CORE_OBJ:.o=.d) $(SKETCH_OBJ:.o=.d)
