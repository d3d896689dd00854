/* EEPROM: the boot counter (the host tells a reboot by it) and the board id. */
#include "persist.h"

#include <avr/eeprom.h>

#include "pins.h"

uint16_t persist_count_boot(void)
{
    uint16_t boots = eeprom_read_word((const uint16_t *)EEPROM_BOOT_COUNT);
    if (boots == 0xFFFF)
        boots = 0;  /* erased EEPROM: first boot */
    boots++;
    eeprom_update_word((uint16_t *)EEPROM_BOOT_COUNT, boots);
    return boots;
}

uint32_t persist_board_id(void)
{
    uint32_t id = eeprom_read_dword((const uint32_t *)EEPROM_BOARD_ID);
    return id == 0xFFFFFFFFUL ? BOARD_ID_DEFAULT : id;
}
