# ATmega328P actuator firmware, its host unit tests and its simavr harness.
#   make -C firmware            firmware (build/firmware.elf, .hex) + harness, prints the size
#   make -C firmware host-test  protocol and scheduler unit tests with the host compiler
# The tools come from Debian: `make debs` at the top level installs them.

MCU := atmega328p
F_CPU := 16000000UL
B := build
SRC := src
PORTABLE := crc16 cobs frame sched command safety
AVR_ONLY := timer outputs uart main

AVR_CC := avr-gcc
AVR_CFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -flto -std=gnu11 -Wall -Wextra -Werror \
	-ffunction-sections -fdata-sections -I$(SRC) $(EXTRA_CFLAGS)
AVR_LDFLAGS := -mmcu=$(MCU) -Os -flto -Wl,--gc-sections
HOST_CFLAGS := -O2 -std=gnu11 -Wall -Wextra -Werror -I$(SRC) -fsanitize=address,undefined \
	-fno-sanitize-recover=all
SIM_CFLAGS := -O2 -std=gnu11 -Wall -Wextra $(shell pkg-config --cflags simavr 2>/dev/null)
SIM_LIBS := $(shell pkg-config --libs simavr 2>/dev/null || echo -lsimavr) -lelf -lutil

HEADERS := $(wildcard $(SRC)/*.h)

.PHONY: all size host-test sim clean tools

all: $(B)/firmware.hex $(B)/sim/harness size

# A missing tool fails with the command that installs it, not a cryptic "not found".
tools:
	@for t in avr-gcc avr-objcopy avr-size; do command -v $$t >/dev/null || \
	  { echo "firmware: $$t is missing: run 'make debs' at the top level (gcc-avr, binutils-avr, avr-libc)"; exit 1; }; done

$(B)/avr/%.o: $(SRC)/%.c $(HEADERS) | tools
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -c -o $@ $<

$(B)/firmware.elf: $(addprefix $(B)/avr/,$(addsuffix .o,$(PORTABLE) $(AVR_ONLY)))
	$(AVR_CC) $(AVR_LDFLAGS) -o $@ $^

$(B)/firmware.hex: $(B)/firmware.elf
	avr-objcopy -O ihex -R .eeprom $< $@

size: $(B)/firmware.elf
	avr-size -C --mcu=$(MCU) $< 2>/dev/null || avr-size $<

$(B)/host/unit_tests: test/test_host.c test/port_host.c $(addprefix $(SRC)/,$(addsuffix .c,$(PORTABLE))) $(HEADERS)
	@mkdir -p $(@D)
	cc $(HOST_CFLAGS) -o $@ test/test_host.c test/port_host.c \
		$(addprefix $(SRC)/,$(addsuffix .c,$(PORTABLE)))

host-test: $(B)/host/unit_tests
	$(B)/host/unit_tests

sim: $(B)/sim/harness

$(B)/sim/harness: sim/harness.c
	@mkdir -p $(@D)
	@pkg-config --exists simavr || { echo "firmware: libsimavr is missing: run 'make debs' at the top level (simavr, libsimavr-dev, libelf-dev, pkg-config)"; exit 1; }
	cc $(SIM_CFLAGS) -o $@ $< $(SIM_LIBS)

clean:
	rm -rf $(B)
