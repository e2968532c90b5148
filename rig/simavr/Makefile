# Simulator harness: the rig firmware on a simulated ATmega328P (simavr; pty bridge modelled on its uart_pty part).
# `make` -> build/magcarrier-simavr (also builds the firmware it runs).
ROOT    := $(abspath ../..)
B       := build
FW      := $(ROOT)/rig/firmware
PKGCONF ?= pkg-config
SIMAVR_CFLAGS := $(shell $(PKGCONF) --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
SIMAVR_LIBS   := -lsimavr -lelf -lutil
CFLAGS  ?= -O2 -g -Wall -Wextra -Wno-unused-parameter
CFLAGS  += -std=gnu11 $(SIMAVR_CFLAGS) -I$(FW)/build

.PHONY: all clean firmware FORCE
all: firmware $(B)/magcarrier-simavr

firmware:
	$(MAKE) -C $(FW)

$(FW)/build/protocol.h: FORCE
	$(MAKE) -C $(FW) build/protocol.h

$(B)/magcarrier-simavr: harness.c $(FW)/build/protocol.h | $(B)
	$(CC) $(CFLAGS) $< -o $@ $(SIMAVR_LIBS)

$(B):
	mkdir -p $@

clean:
	rm -rf $(B)
