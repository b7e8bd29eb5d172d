/* Raspberry Pi Pico (RP2040, 2 MiB W25Q16 flash). The last two 4 KiB sectors are kept out of
   the image: they hold the beacon's configuration log (beacon_fw::store::LogStore). */
MEMORY {
    BOOT2 : ORIGIN = 0x10000000, LENGTH = 0x100
    FLASH : ORIGIN = 0x10000100, LENGTH = 2048K - 0x100 - 8K
    RAM   : ORIGIN = 0x20000000, LENGTH = 256K
}
