# batak board firmware: ATmega2560 (Arduino Mega 2560) at 16 MHz.
#   make            firmware image build/batak_board.elf / .hex
#   make test       host unit tests of the protocol logic (system gcc)
#   make harness    the simavr emulator harness build/batak_harness
MCU      = atmega2560
F_CPU    = 16000000UL
BUILD    = build
SRC      = src
AVR_CC   = avr-gcc
OBJCOPY  = avr-objcopy
AVR_SIZE = avr-size
CC      ?= cc
CFLAGS_COMMON = -std=c11 -Wall -Wextra -Werror -Os
AVR_CFLAGS = $(CFLAGS_COMMON) -mmcu=$(MCU) -DF_CPU=$(F_CPU) -ffunction-sections -fdata-sections
AVR_LDFLAGS = -mmcu=$(MCU) -Wl,--gc-sections
LOGIC = cobs.c crc16.c frame.c proto.c
HW = main.c timebase.c uart.c capture.c leds.c persist.c
HDRS = $(wildcard $(SRC)/*.h)

all: $(BUILD)/batak_board.hex

$(BUILD)/batak_board.elf: $(addprefix $(SRC)/,$(LOGIC) $(HW)) $(HDRS) | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) $(AVR_LDFLAGS) -o $@ $(filter %.c,$^)
	$(AVR_SIZE) $@

$(BUILD)/batak_board.hex: $(BUILD)/batak_board.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

$(BUILD)/test_proto: test/test_proto.c test/tinytest.h $(addprefix $(SRC)/,$(LOGIC)) $(HDRS) | $(BUILD)
	$(CC) -std=c11 -Wall -Wextra -Werror -O1 -g -fsanitize=address,undefined -I$(SRC) -o $@ test/test_proto.c $(addprefix $(SRC)/,$(LOGIC))

test: $(BUILD)/test_proto
	./$(BUILD)/test_proto

$(BUILD)/batak_harness: harness/harness.c | $(BUILD)
	$(CC) -std=gnu11 -Wall -Wextra -O2 $(shell pkg-config --cflags simavr) -o $@ $< \
		$(shell pkg-config --libs simavr) -lelf -lutil

harness: $(BUILD)/batak_harness $(BUILD)/batak_board.elf

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)

.PHONY: all test harness clean
