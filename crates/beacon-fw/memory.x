/* Raspberry Pi Pico (RP2040, 2 MiB W25Q16 flash). The last 4 KiB sector is kept out of the
   image: it holds the beacon's configuration record. */
MEMORY {
    BOOT2 : ORIGIN = 0x10000000, LENGTH = 0x100
    FLASH : ORIGIN = 0x10000100, LENGTH = 2048K - 0x100 - 4K
    RAM   : ORIGIN = 0x20000000, LENGTH = 256K
}
