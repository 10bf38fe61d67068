/* Read-only tables in program memory. The AVR copies ordinary const data into its 2 KB of RAM at
 * start-up; PROGMEM data stays in flash and is read with LPM. */
#ifndef RAESS_HAL_ROM_H
#define RAESS_HAL_ROM_H

#include <avr/pgmspace.h>

#define HAL_ROM PROGMEM
#define hal_rom_u8(p) pgm_read_byte(p)
#define hal_rom_i32(p) ((int32_t)pgm_read_dword(p))

#define hal_rom_u32(p) pgm_read_dword(p)

#endif /* RAESS_HAL_ROM_H */
