/* Wire on TWI1 (datasheet 33.7: master mode), every wait bounded so that a hung bus returns an error and the
 * sketch's loop (and its watchdog reset) goes on. */
#include "Wire.h"

#include "due_pins.h"
#include "sam3x8e.h"

#define TWI_WAIT 100000u /* status polls before a transfer is given up: about 10 ms at 84 MHz */

TwoWire Wire;

static bool wait_for(uint32_t flag)
{
    for (uint32_t i = 0; i < TWI_WAIT; ++i) {
        uint32_t sr = TWI1_SR;
        if (sr & TWI1_SR_NACK) return false;
        if (sr & flag) return true;
    }
    return false;
}

void TwoWire::begin(void)
{
    PMC_PCER0 = (1u << ID_PIOB) | (1u << ID_TWI1);
    PIO_PDR(DUE_TWI1_PORT) = (1u << DUE_TWI1_SDA_BIT) | (1u << DUE_TWI1_SCL_BIT);
    PIO_ABSR(DUE_TWI1_PORT) &= ~((1u << DUE_TWI1_SDA_BIT) | (1u << DUE_TWI1_SCL_BIT)); /* peripheral A */
    TWI1_CR = TWI1_CR_SWRST;
    (void)TWI1_RHR;
    TWI1_CR = TWI1_CR_SVDIS | TWI1_CR_MSDIS;
    TWI1_CR = TWI1_CR_MSEN;
    setClock(100000u);
}

/* SCL low and high times: ((CxDIV * 2^CKDIV) + 4) master clock periods each (33.11.5). */
void TwoWire::setClock(uint32_t hz)
{
    uint32_t div = F_CPU / (2u * hz) - 4u, ckdiv = 0;
    while (div > 255u && ckdiv < 7u) {
        div >>= 1;
        ++ckdiv;
    }
    TWI1_CWGR = TWI1_CWGR_CLDIV(div) | TWI1_CWGR_CHDIV(div) | TWI1_CWGR_CKDIV(ckdiv);
}

void TwoWire::beginTransmission(int addr)
{
    address = (uint8_t)addr;
    tx_len = 0;
}

size_t TwoWire::write(uint8_t byte)
{
    if (tx_len >= sizeof tx) return 0;
    tx[tx_len++] = byte;
    return 1;
}

uint8_t TwoWire::endTransmission(bool stop)
{
    if (!stop) { /* the register to read from: sent as the internal address of the next requestFrom */
        if (tx_len > 3u) return 1;
        internal = 0;
        for (uint8_t i = 0; i < tx_len; ++i) internal = (internal << 8) | tx[i];
        internal_len = tx_len;
        return 0;
    }
    TWI1_MMR = TWI1_MMR_DADR(address) | TWI1_MMR_IADRSZ(0u);
    for (uint8_t i = 0; i < tx_len; ++i) {
        TWI1_THR = tx[i];
        if (!wait_for(TWI1_SR_TXRDY)) return i == 0 ? 2 : 4;
    }
    TWI1_CR = TWI1_CR_STOP;
    return wait_for(TWI1_SR_TXCOMP) ? 0 : 4;
}

uint8_t TwoWire::requestFrom(int addr, int n)
{
    if (n > (int)sizeof rx) n = (int)sizeof rx;
    rx_len = rx_pos = 0;
    TWI1_MMR = TWI1_MMR_DADR((uint32_t)addr) | TWI1_MMR_MREAD | TWI1_MMR_IADRSZ(internal_len);
    TWI1_IADR = TWI1_IADR_IADR(internal);
    internal_len = 0;
    TWI1_CR = n == 1 ? (TWI1_CR_START | TWI1_CR_STOP) : TWI1_CR_START;
    for (int i = 0; i < n; ++i) {
        if (i == n - 1 && n > 1) TWI1_CR = TWI1_CR_STOP; /* before the last byte is received (33.7.3.6) */
        if (!wait_for(TWI1_SR_RXRDY)) break;
        rx[rx_len++] = (uint8_t)TWI1_RHR;
    }
    wait_for(TWI1_SR_TXCOMP);
    return rx_len;
}

int TwoWire::read(void) { return rx_pos < rx_len ? rx[rx_pos++] : -1; }
