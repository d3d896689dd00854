/* What the board keeps in EEPROM across resets: its boot counter and its id. */
#ifndef BATAK_PERSIST_H
#define BATAK_PERSIST_H
#include <stdint.h>

/* Count this boot (an erased EEPROM counts from 0) and return the new count. */
uint16_t persist_count_boot(void);
/* The board id written at EEPROM_BOARD_ID, or BOARD_ID_DEFAULT when erased. */
uint32_t persist_board_id(void);
#endif
