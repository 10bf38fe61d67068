/* Read-only tables: on a von Neumann machine, ordinary const data (see hal/avr/hal_rom.h). */
#ifndef RAESS_HAL_ROM_H
#define RAESS_HAL_ROM_H

#define HAL_ROM
#define hal_rom_u8(p) (*(const uint8_t *)(p))
#define hal_rom_i32(p) (*(const int32_t *)(p))

#define hal_rom_u32(p) (*(const uint32_t *)(p))

#endif /* RAESS_HAL_ROM_H */
