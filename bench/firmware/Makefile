# Build the rig's firmware (thrust_rig.ino) with Debian's AVR toolchain and Arduino core:
#   apt-get install gcc-avr avr-libc binutils-avr arduino-core-avr
#   make                      # Arduino Mega 2560, the board the sketch names
#   make BOARD=uno            # Arduino Uno (ATmega328P)
#   make BUILD_DIR=/tmp/fw    # build elsewhere (the ELF is $(BUILD_DIR)/thrust_rig-$(BOARD).elf)
# The sketch is compiled with -Wall -Wextra -Werror: a warning fails the build. The Arduino
# core is compiled quietly (its warnings are not ours to fix).
# Flash it with: avrdude -p $(MCU) -c wiring|arduino -P /dev/ttyACM0 -b 115200 -U flash:w:<hex>

BOARD ?= mega2560
SKETCH_DIR := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD_DIR ?= $(SKETCH_DIR)build
ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
CORE := $(ARDUINO_AVR)/cores/arduino

ifeq ($(BOARD),mega2560)
MCU := atmega2560
VARIANT := mega
BOARD_MACRO := ARDUINO_AVR_MEGA2560
else ifeq ($(BOARD),uno)
MCU := atmega328p
VARIANT := standard
BOARD_MACRO := ARDUINO_AVR_UNO
else
$(error BOARD=$(BOARD): choose mega2560 or uno)
endif

F_CPU := 16000000L
OUT := $(BUILD_DIR)/$(BOARD)
ELF := $(BUILD_DIR)/thrust_rig-$(BOARD).elf
HEX := $(BUILD_DIR)/thrust_rig-$(BOARD).hex

CC := avr-gcc
CXX := avr-g++
DEFS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10813 -D$(BOARD_MACRO) -DARDUINO_ARCH_AVR \
        -DDECIMAL_DIG=__DECIMAL_DIG__
INCLUDES := -I$(CORE) -I$(ARDUINO_AVR)/variants/$(VARIANT)
COMMON := -Os -g -ffunction-sections -fdata-sections -MMD $(DEFS) $(INCLUDES)
CXXFLAGS := $(COMMON) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics
CFLAGS := $(COMMON) -std=gnu11
WARN := -Wall -Wextra -Werror
LDFLAGS := -mmcu=$(MCU) -Os -Wl,--gc-sections

CORE_C := $(wildcard $(CORE)/*.c)
CORE_CPP := $(wildcard $(CORE)/*.cpp)
CORE_S := $(wildcard $(CORE)/*.S)
CORE_OBJ := $(patsubst $(CORE)/%,$(OUT)/core/%.o,$(CORE_C) $(CORE_CPP) $(CORE_S))

.PHONY: all hex clean
all: $(ELF)
hex: $(HEX)

$(OUT)/core/%.c.o: $(CORE)/%.c
	@mkdir -p $(@D)
	$(CC) $(CFLAGS) -w -c $< -o $@

$(OUT)/core/%.cpp.o: $(CORE)/%.cpp
	@mkdir -p $(@D)
	$(CXX) $(CXXFLAGS) -w -c $< -o $@

$(OUT)/core/%.S.o: $(CORE)/%.S
	@mkdir -p $(@D)
	$(CC) $(COMMON) -x assembler-with-cpp -c $< -o $@

# The Arduino IDE's one preprocessing step that matters here: the sketch becomes C++ that
# includes Arduino.h (its functions are declared before use, so no prototypes are needed).
$(OUT)/thrust_rig.cpp: $(SKETCH_DIR)thrust_rig.ino
	@mkdir -p $(@D)
	printf '#include <Arduino.h>\n#line 1 "%s"\n' '$<' > $@
	cat $< >> $@

$(OUT)/thrust_rig.o: $(OUT)/thrust_rig.cpp
	$(CXX) $(CXXFLAGS) $(WARN) -c $< -o $@

$(ELF): $(OUT)/thrust_rig.o $(CORE_OBJ)
	$(CC) $(LDFLAGS) -o $@ $^ -lm
	avr-size $@

$(HEX): $(ELF)
	avr-objcopy -O ihex -R .eeprom $< $@

clean:
	rm -rf $(OUT) $(ELF) $(HEX)

-include $(wildcard $(OUT)/*.d $(OUT)/core/*.d)
