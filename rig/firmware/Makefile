# Firmware of the magcarrier rig for the Arduino Uno, built with Debian's avr-gcc, avr-libc and
# arduino-core-avr (no IDE). `make` -> build/magcarrier_rig.elf and .hex; `make flash PORT=...`.
ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
CORE    := $(ARDUINO_AVR)/cores/arduino
VARIANT := $(ARDUINO_AVR)/variants/standard
MCU     ?= atmega328p
F_CPU   ?= 16000000L
PORT    ?= /dev/ttyACM0
ROOT    := $(abspath ../..)
PYTHON  ?= $(firstword $(wildcard $(ROOT)/.venv/bin/python) python3)
B       := build
SPEC    := $(ROOT)/rig/protocol/protocol.toml
GEN     := $(ROOT)/rig/protocol/gen_header.py

CC      := avr-gcc
CXX     := avr-g++
OBJCOPY := avr-objcopy
SIZE    := avr-size
DEFS    := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10813 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR \
           -DSERIAL_RX_BUFFER_SIZE=256 -DSERIAL_TX_BUFFER_SIZE=128
INCS    := -I$(CORE) -I$(VARIANT) -I$(B) -I.
OPT     := -Os -g -ffunction-sections -fdata-sections -Wall -Wextra
CFLAGS  := $(DEFS) $(INCS) $(OPT) -std=gnu11
CXXFLAGS:= $(DEFS) $(INCS) $(OPT) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -fpermissive
LDFLAGS := -mmcu=$(MCU) -Os -Wl,--gc-sections

CORE_C   := wiring.c wiring_digital.c wiring_analog.c hooks.c WInterrupts.c
CORE_CXX := HardwareSerial.cpp HardwareSerial0.cpp Print.cpp main.cpp abi.cpp new.cpp
CORE_OBJ := $(CORE_C:%.c=$(B)/core/%.o) $(CORE_CXX:%.cpp=$(B)/core/%.o)
APP_OBJ  := $(B)/frame.o $(B)/magcarrier_rig.o

.PHONY: all clean flash size host
all: $(B)/magcarrier_rig.hex size

$(B)/protocol.h: $(SPEC) $(GEN) $(ROOT)/magcarrier/rig/link/protocol_spec.py
	$(PYTHON) $(GEN) $@

$(B)/core/%.o: $(CORE)/%.c | $(B)/core
	$(CC) $(CFLAGS) -w -c $< -o $@
$(B)/core/%.o: $(CORE)/%.cpp | $(B)/core
	$(CXX) $(CXXFLAGS) -w -c $< -o $@
$(B)/frame.o: frame.c frame.h $(B)/protocol.h
	$(CC) $(CFLAGS) -c $< -o $@
$(B)/magcarrier_rig.o: magcarrier_rig.cpp frame.h $(B)/protocol.h
	$(CXX) $(CXXFLAGS) -c $< -o $@
$(B)/core:
	mkdir -p $@

$(B)/magcarrier_rig.elf: $(APP_OBJ) $(CORE_OBJ)
	$(CC) $(LDFLAGS) $^ -o $@
$(B)/magcarrier_rig.hex: $(B)/magcarrier_rig.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

size: $(B)/magcarrier_rig.elf
	@$(SIZE) $<

# Native build of the frame codec (tests compare it with the host codec through ctypes).
host: $(B)/host/libframe.so
$(B)/host/libframe.so: frame.c frame.h $(B)/protocol.h
	mkdir -p $(B)/host
	gcc -O2 -Wall -Wextra -fPIC -shared -I$(B) -I. frame.c -o $@

flash: $(B)/magcarrier_rig.hex
	avrdude -p $(MCU) -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(B)
