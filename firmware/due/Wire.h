/* Wire on the SAM3X8E's TWI1 (the Due's SDA/SCL, pins 20 and 21), master only, polled with bounded waits.
 * endTransmission(false) keeps up to 3 bytes written as the internal address of the next requestFrom, which the
 * TWI sends after a repeated start (the MPU-6050's register read). Only the calls the sketch makes. */
#ifndef QT_DUE_WIRE_H
#define QT_DUE_WIRE_H

#include "Arduino.h"

class TwoWire {
public:
    void begin(void);
    void setClock(uint32_t hz);
    void beginTransmission(int address);
    size_t write(uint8_t byte);
    uint8_t endTransmission(bool stop = true); /* 0 sent, 1 too long, 2 address NACK, 4 other error */
    uint8_t requestFrom(int address, int n);   /* bytes received */
    int read(void);                             /* the next received byte, -1 if none */
private:
    uint8_t address = 0, tx_len = 0, rx_len = 0, rx_pos = 0, internal_len = 0;
    uint32_t internal = 0;
    uint8_t tx[16], rx[32];
};

extern TwoWire Wire;

#endif
