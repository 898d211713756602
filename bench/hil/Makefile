# The hardware-in-the-loop harness: simrig runs the firmware ELF in simavr.
#   apt-get install simavr libsimavr-dev libsimavrparts1 libelf-dev pkg-config gcc
#   make BUILD_DIR=/tmp/hil      # -> $(BUILD_DIR)/simrig
HIL_DIR := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD_DIR ?= $(HIL_DIR)build
CC ?= cc
CFLAGS := -O2 -Wall -Wextra -Werror $(shell pkg-config --cflags simavr)
LIBS := $(shell pkg-config --libs simavr) -lelf -lutil

.PHONY: all clean
all: $(BUILD_DIR)/simrig

$(BUILD_DIR)/simrig: $(HIL_DIR)simrig.c
	@mkdir -p $(@D)
	$(CC) $(CFLAGS) $< $(LIBS) -o $@

clean:
	rm -f $(BUILD_DIR)/simrig
