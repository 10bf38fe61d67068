# raess-avr-board: the simavr board runner (an emulated Arduino UNO for the AVR firmware image).
# Output in build/ (git-ignored). Called from firmware/Makefile's `avr` / `avr-board` targets.
CC ?= cc
B := build
CFLAGS := -std=gnu11 -O2 -g -Wall -Wextra -Werror -Wshadow -Wno-unused-parameter \
          -I/usr/include/simavr -I/usr/include/simavr/parts -I../../firmware/hal
# the sim-I/O wire format is the firmware's (one header for both ends)
WIRE := ../../firmware/hal/simio_wire.h
LDLIBS := -lsimavr -lelf -lpthread

.PHONY: all clean
all: $(B)/raess-avr-board

$(B)/raess-avr-board: raess_avr_board.c $(WIRE) Makefile
	@mkdir -p $(B)
	$(CC) $(CFLAGS) -o $@ $< $(LDLIBS)

clean:
	rm -rf $(B)
