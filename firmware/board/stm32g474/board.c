/* The STM32G474 board: the bridge on a microcontroller (docs/firmware.md). It drives an AD5676R
 * DAC (six valve channels, feeding the V/I stages), three AD7606 ADCs sampled at one instant (18
 * inputs), the amplifier enable and the e-stop loop, the power unit's two outputs (pump, dump valve)
 * and five contacts, FDCAN1 or USART1, and the IWDG as the last line. It knows no protocol: it
 * moves frames and bytes between the wire and the core. */
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "bridge.h"
#include "pins.h"
#include "regs.h"

#ifndef BRIDGE_TRANSPORT
#define BRIDGE_TRANSPORT BRIDGE_CAN
#endif
#ifndef BRIDGE_WATCHDOG_US
#define BRIDGE_WATCHDOG_US 5000u   /* until the host's CONFIG sets it */
#endif
#define SYSCLK_HZ 150000000u        /* HSE 8 MHz / 2 * 75 / 2 */
#define UART_BAUD 2000000u
#define IWDG_RELOAD 50u             /* LSI 32 kHz / 32 = 1 kHz: the MCU resets 50 ms after the loop stops */
#define ADC_CHIPS 3u
#define ADC_CHANNELS 8u

static struct bridge br;

/* ---- GPIO helpers ---- */
static void pin_mode(uint32_t port, unsigned pin, uint32_t mode)
{
    GPIO_MODER(port) = (GPIO_MODER(port) & ~(3u << (2 * pin))) | (mode << (2 * pin));
}

static void pin_pull(uint32_t port, unsigned pin, uint32_t pull)
{
    GPIO_PUPDR(port) = (GPIO_PUPDR(port) & ~(3u << (2 * pin))) | (pull << (2 * pin));
}

static void pin_af(uint32_t port, unsigned pin, uint32_t af)
{
    pin_mode(port, pin, GPIO_MODE_AF);
    GPIO_OSPEEDR(port) |= 3u << (2 * pin);
    if (pin < 8)
        GPIO_AFRL(port) = (GPIO_AFRL(port) & ~(0xFu << (4 * pin))) | (af << (4 * pin));
    else
        GPIO_AFRH(port) = (GPIO_AFRH(port) & ~(0xFu << (4 * (pin - 8)))) | (af << (4 * (pin - 8)));
}

static void pin_set(uint32_t port, unsigned pin, bool high)
{
    GPIO_BSRR(port) = high ? (1u << pin) : (1u << (pin + 16));
}

static bool pin_get(uint32_t port, unsigned pin) { return (GPIO_IDR(port) >> pin) & 1u; }

/* ---- clocks, time, watchdog ---- */
static void clock_init(void)
{
    RCC_APB1ENR1 |= RCC_APB1ENR1_PWR;
    PWR_CR1 = (PWR_CR1 & ~(3u << 9)) | PWR_CR1_VOS_RANGE1;
    while (PWR_SR2 & PWR_SR2_VOSF) {
    }
    FLASH_ACR = (FLASH_ACR & ~FLASH_ACR_LATENCY_MASK) | 4u | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;
    RCC_CR |= RCC_CR_HSEON;
    while (!(RCC_CR & RCC_CR_HSERDY)) {
    }
    RCC_PLLCFGR = RCC_PLLCFGR_SRC_HSE | ((2u - 1u) << RCC_PLLCFGR_M_SHIFT) | (75u << RCC_PLLCFGR_N_SHIFT) |
                  RCC_PLLCFGR_REN | (0u << RCC_PLLCFGR_R_SHIFT);
    RCC_CR |= RCC_CR_PLLON;
    while (!(RCC_CR & RCC_CR_PLLRDY)) {
    }
    RCC_CFGR = (RCC_CFGR & ~3u) | RCC_CFGR_SW_PLL;   /* AHB, APB1, APB2 undivided: 150 MHz */
    while (((RCC_CFGR >> RCC_CFGR_SWS_SHIFT) & 3u) != RCC_CFGR_SW_PLL) {
    }
    RCC_AHB2ENR |= RCC_AHB2ENR_GPIOA | RCC_AHB2ENR_GPIOB | RCC_AHB2ENR_GPIOC;
    RCC_APB1ENR1 |= RCC_APB1ENR1_TIM2 | RCC_APB1ENR1_SPI2 | RCC_APB1ENR1_FDCAN;
    RCC_APB2ENR |= RCC_APB2ENR_SPI1 | RCC_APB2ENR_USART1;
}

static void timer_init(void)
{
    TIM2_PSC = SYSCLK_HZ / 1000000u - 1u;   /* 1 MHz */
    TIM2_ARR = 0xFFFFFFFFu;
    TIM2_EGR = 1u;
    TIM2_CR1 = 1u;
}

static uint32_t now_us(void) { return TIM2_CNT; }

static void iwdg_init(void)
{
    IWDG_KR = IWDG_KEY_START;
    IWDG_KR = IWDG_KEY_ACCESS;
    IWDG_PR = 3u;                /* /32 */
    IWDG_RLR = IWDG_RELOAD;
    while (IWDG_SR) {
    }
    IWDG_KR = IWDG_KEY_RELOAD;
}

/* ---- amplifier enable, power unit outputs, e-stop loop and the chain's contacts ---- */
#define POWER_OFF_BSRR ((1u << (PUMP_RUN_PIN + 16)) | (1u << (DUMP_CLOSE_PIN + 16)))

static const struct {
    uint8_t pin;
    uint32_t bit;
} contacts[] = {{GATE_PIN, BOARD_IN_GATE_CLOSED}, {RUN_KEY_PIN, BOARD_IN_RUN_KEY}, {PUMP_FB_PIN, BOARD_IN_PUMP_RUNNING},
                {FILTER_OK_PIN, BOARD_IN_FILTER_OK}, {OIL_TEMP_OK_PIN, BOARD_IN_OIL_TEMP_OK}};

static void io_init(void)
{
    /* the outputs' latches low before they are outputs: no glitch energises anything */
    GPIO_BSRR(IO_PORT) = (1u << (AMP_ENABLE_PIN + 16)) | POWER_OFF_BSRR;
    pin_mode(IO_PORT, AMP_ENABLE_PIN, GPIO_MODE_OUT);
    pin_mode(IO_PORT, PUMP_RUN_PIN, GPIO_MODE_OUT);
    pin_mode(IO_PORT, DUMP_CLOSE_PIN, GPIO_MODE_OUT);
    pin_mode(IO_PORT, ESTOP_PIN, GPIO_MODE_IN);
    pin_pull(IO_PORT, ESTOP_PIN, GPIO_PULL_DOWN);      /* a broken wire reads as an open loop */
    pin_mode(IO_PORT, SUPPLY_OK_PIN, GPIO_MODE_IN);
    pin_pull(IO_PORT, SUPPLY_OK_PIN, GPIO_PULL_DOWN);
    for (unsigned i = 0; i < sizeof contacts / sizeof contacts[0]; i++) {
        pin_mode(IO_PORT, contacts[i].pin, GPIO_MODE_IN);
        pin_pull(IO_PORT, contacts[i].pin, GPIO_PULL_DOWN);   /* a broken wire reads unsafe */
    }
    pin_mode(IO_PORT, LED_PIN, GPIO_MODE_OUT);
}

void board_power_outputs(bool pump_run, bool dump_closed)
{
    /* one BSRR write: both pins change at once (set bits 0-15, reset bits 16-31) */
    GPIO_BSRR(IO_PORT) = (pump_run ? 1u << PUMP_RUN_PIN : 1u << (PUMP_RUN_PIN + 16)) |
                         (dump_closed ? 1u << DUMP_CLOSE_PIN : 1u << (DUMP_CLOSE_PIN + 16));
}

void board_amp_enable(bool on)
{
    pin_set(IO_PORT, AMP_ENABLE_PIN, on);
    pin_set(IO_PORT, LED_PIN, on);
}

uint32_t board_inputs(void)
{
    uint32_t in = 0;
    if (!pin_get(IO_PORT, ESTOP_PIN))
        in |= BOARD_IN_ESTOP;
    if (!pin_get(IO_PORT, SUPPLY_OK_PIN))
        in |= BOARD_IN_SUPPLY_LOW;
    uint32_t idr = GPIO_IDR(IO_PORT);                    /* the contacts at one instant */
    for (unsigned i = 0; i < sizeof contacts / sizeof contacts[0]; i++)
        if ((idr >> contacts[i].pin) & 1u)
            in |= contacts[i].bit;
    return in;
}

/* ---- SPI ---- */
static void spi_init(uint32_t spi, uint32_t mode, unsigned br_div, unsigned bits)
{
    SPI_CR1(spi) = 0;
    SPI_CR2(spi) = ((bits - 1u) << SPI_CR2_DS_SHIFT) | (bits <= 8 ? SPI_CR2_FRXTH : 0u);
    SPI_CR1(spi) = mode | SPI_CR1_MSTR | SPI_CR1_SSM | SPI_CR1_SSI | (br_div << SPI_CR1_BR_SHIFT) | SPI_CR1_SPE;
}

static uint16_t spi_xfer16(uint32_t spi, uint16_t v)
{
    while (!(SPI_SR(spi) & SPI_SR_TXE)) {
    }
    SPI_DR16(spi) = v;
    while (!(SPI_SR(spi) & SPI_SR_RXNE)) {
    }
    return SPI_DR16(spi);
}

static void spi_xfer8(uint32_t spi, uint8_t v)
{
    while (!(SPI_SR(spi) & SPI_SR_TXE)) {
    }
    SPI_DR8(spi) = v;
    while (!(SPI_SR(spi) & SPI_SR_RXNE)) {
    }
    (void)SPI_DR8(spi);
}

/* ---- DAC: AD5676R, command 0001 writes an input register, LDAC updates all six at once ---- */
#define AD5676_CMD_WRITE_INPUT 0x1u
#define AD5676_CMD_INTERNAL_REF 0x7u

static void dac_frame(uint8_t cmd, uint8_t addr, uint16_t data)
{
    pin_set(DAC_SCK_PORT, DAC_SYNC_PIN, false);
    spi_xfer8(DAC_SPI, (uint8_t)((cmd << 4) | (addr & 0xFu)));
    spi_xfer8(DAC_SPI, (uint8_t)(data >> 8));
    spi_xfer8(DAC_SPI, (uint8_t)data);
    while (SPI_SR(DAC_SPI) & SPI_SR_BSY) {
    }
    pin_set(DAC_SCK_PORT, DAC_SYNC_PIN, true);
}

static void dac_init(void)
{
    pin_set(DAC_SCK_PORT, DAC_SYNC_PIN, true);
    pin_set(DAC_SCK_PORT, DAC_LDAC_PIN, true);
    pin_mode(DAC_SCK_PORT, DAC_SYNC_PIN, GPIO_MODE_OUT);
    pin_mode(DAC_SCK_PORT, DAC_LDAC_PIN, GPIO_MODE_OUT);
    pin_af(DAC_SCK_PORT, DAC_SCK_PIN, 5);
    pin_af(DAC_SCK_PORT, DAC_MOSI_PIN, 5);
    pin_af(DAC_SCK_PORT, DAC_MISO_PIN, 5);
    spi_init(DAC_SPI, SPI_CR1_CPHA, 2u, 8u);          /* mode 1, 150 MHz / 8 = 18.75 MHz (AD5676R: <= 50) */
    dac_frame(AD5676_CMD_INTERNAL_REF, 0, 0);          /* the internal 2.5 V reference on */
}

void board_dac_write(const uint16_t codes[BP_VALVES])
{
    for (unsigned k = 0; k < BP_VALVES; k++)          /* a 12-bit protocol code to the 16-bit DAC: midscale is null */
        dac_frame(AD5676_CMD_WRITE_INPUT, (uint8_t)k, (uint16_t)(codes[k] << (16u - BP_DAC_BITS)));
    pin_set(DAC_SCK_PORT, DAC_LDAC_PIN, false);        /* LDAC low >= 20 ns: all six outputs at once */
    __asm__ volatile("nop; nop; nop; nop; nop; nop");
    pin_set(DAC_SCK_PORT, DAC_LDAC_PIN, true);
}

/* ---- ADCs: three AD7606, ±10 V range, two's complement; one CONVST, then read each ---- */
static void adc_init(void)
{
    static const uint8_t cs[ADC_CHIPS] = {ADC_CS0_PIN, ADC_CS1_PIN, ADC_CS2_PIN};
    for (unsigned i = 0; i < ADC_CHIPS; i++) {
        pin_set(ADC_PORT, cs[i], true);
        pin_mode(ADC_PORT, cs[i], GPIO_MODE_OUT);
    }
    pin_set(ADC_PORT, ADC_CONVST_PIN, true);
    pin_mode(ADC_PORT, ADC_CONVST_PIN, GPIO_MODE_OUT);
    pin_mode(ADC_PORT, ADC_BUSY_PIN, GPIO_MODE_IN);
    pin_mode(ADC_PORT, ADC_RESET_PIN, GPIO_MODE_OUT);
    pin_af(ADC_PORT, ADC_SCK_PIN, 5);
    pin_af(ADC_PORT, ADC_MISO_PIN, 5);
    spi_init(ADC_SPI, SPI_CR1_CPOL | SPI_CR1_CPHA, 2u, 16u);   /* 150 MHz / 8 = 18.75 MHz (AD7606: <= 23.5) */
    pin_set(ADC_PORT, ADC_RESET_PIN, true);             /* RESET pulse >= 50 ns after power-up */
    for (volatile int i = 0; i < 20; i++) {
    }
    pin_set(ADC_PORT, ADC_RESET_PIN, false);
}

static bool adc_convert(int16_t out[ADC_CHIPS][ADC_CHANNELS])
{
    static const uint8_t cs[ADC_CHIPS] = {ADC_CS0_PIN, ADC_CS1_PIN, ADC_CS2_PIN};
    pin_set(ADC_PORT, ADC_CONVST_PIN, false);          /* all 24 channels sample now */
    __asm__ volatile("nop; nop; nop; nop; nop; nop; nop; nop");
    pin_set(ADC_PORT, ADC_CONVST_PIN, true);
    uint32_t t0 = now_us();
    while (pin_get(ADC_PORT, ADC_BUSY_PIN))             /* conversion: about 4 µs without oversampling */
        if (now_us() - t0 > 20u)
            return false;
    for (unsigned i = 0; i < ADC_CHIPS; i++) {
        pin_set(ADC_PORT, cs[i], false);
        for (unsigned c = 0; c < ADC_CHANNELS; c++)
            out[i][c] = (int16_t)spi_xfer16(ADC_SPI, 0);
        pin_set(ADC_PORT, cs[i], true);
    }
    return true;
}

void board_adc_sample(struct board_sample *s)
{
    int16_t raw[ADC_CHIPS][ADC_CHANNELS];
    if (!adc_convert(raw)) {
        memset(s, 0, sizeof *s);                       /* at a rail: the host sees a sensor fault */
        bridge_board_fault(&br);
        return;
    }
    for (unsigned k = 0; k < BP_VALVES; k++) {         /* ±10 V two's complement to offset binary */
        s->length[k] = (uint16_t)((uint16_t)raw[0][k] ^ 0x8000u);
        s->pressure[k] = (uint16_t)((uint16_t)raw[1][k] ^ 0x8000u);
    }
    s->supply = (uint16_t)((uint16_t)raw[ADC_SUPPLY_CHIP][ADC_SUPPLY_CH] ^ 0x8000u);
    s->oil_temperature = (uint16_t)((uint16_t)raw[ADC_OIL_CHIP][ADC_OIL_CH] ^ 0x8000u);
}

/* ---- FDCAN1 ---- */
static void can_init(void)
{
    pin_af(CAN_PORT, CAN_RX_PIN, 9);
    pin_af(CAN_PORT, CAN_TX_PIN, 9);
    RCC_CCIPR = (RCC_CCIPR & ~(3u << RCC_CCIPR_FDCANSEL_SHIFT)) | (RCC_CCIPR_FDCANSEL_PCLK1 << RCC_CCIPR_FDCANSEL_SHIFT);
    FDCAN_CCCR |= FDCAN_CCCR_INIT;
    while (!(FDCAN_CCCR & FDCAN_CCCR_INIT)) {
    }
    FDCAN_CCCR |= FDCAN_CCCR_CCE;
    for (uint32_t a = SRAMCAN_BASE; a < SRAMCAN_BASE + SRAMCAN_SIZE; a += 4)
        REG32(a) = 0;
    /* nominal 1 Mbit/s: 150 MHz / 5 = 30 MHz, 30 tq (1 + 23 + 6): sample point 80 % */
    FDCAN_NBTP = (5u << 25) | ((5u - 1u) << 16) | ((23u - 1u) << 8) | (6u - 1u);
    /* data phase 5 Mbit/s: 150 MHz / 1, 30 tq (1 + 23 + 6), transceiver delay compensation */
    FDCAN_DBTP = FDCAN_DBTP_TDC | (0u << 16) | ((23u - 1u) << 8) | ((6u - 1u) << 4) | (3u - 1u);
    FDCAN_TDCR = (23u << 8);
    /* one standard filter: the host's identifiers 0x070..0x0FF to FIFO 0; reject the rest */
    REG32(SRAMCAN_FLS) = FDCAN_SF_RANGE | FDCAN_SF_TO_FIFO0 | (BP_CAN_CONFIG_ID << 16) | 0x0FFu;
    FDCAN_RXGFC = (1u << FDCAN_RXGFC_LSS_SHIFT) | FDCAN_RXGFC_ANFS_REJECT | FDCAN_RXGFC_ANFE_REJECT |
                  FDCAN_RXGFC_RRFS | FDCAN_RXGFC_RRFE;
    FDCAN_TXBC = 0;                                    /* Tx FIFO mode */
    FDCAN_CCCR |= FDCAN_CCCR_FDOE | FDCAN_CCCR_BRSE;
    FDCAN_CCCR &= ~FDCAN_CCCR_INIT;
    while (FDCAN_CCCR & FDCAN_CCCR_INIT) {
    }
}

static uint8_t dlc_of(uint8_t len)
{
    static const uint8_t fd_len[] = {12, 16, 20, 24, 32, 48, 64};
    if (len <= 8)
        return len;
    for (uint8_t i = 0; i < sizeof fd_len; i++)
        if (len <= fd_len[i])
            return (uint8_t)(9 + i);
    return 15;
}

static uint8_t len_of(uint8_t dlc)
{
    static const uint8_t fd_len[] = {12, 16, 20, 24, 32, 48, 64};
    return dlc <= 8 ? dlc : fd_len[dlc - 9];
}

int board_can_send(uint32_t id, const uint8_t *data, uint8_t len, bool fd)
{
    uint32_t q = FDCAN_TXFQS;
    if (FDCAN_TXFQS_FREE(q) == 0)
        return -1;                                      /* the bus is not draining: counted by the core */
    unsigned put = FDCAN_TXFQS_PUT(q);
    volatile uint32_t *e = (volatile uint32_t *)(SRAMCAN_TB + put * SRAMCAN_ELEMENT);
    uint8_t dlc = dlc_of(len), n = len_of(dlc);
    e[0] = (id & 0x7FFu) << FDCAN_E0_STDID_SHIFT;
    e[1] = ((uint32_t)dlc << FDCAN_E1_DLC_SHIFT) | (fd ? FDCAN_E1_FDF | FDCAN_E1_BRS : 0u);
    for (unsigned w = 0; w < (n + 3u) / 4u; w++) {
        uint32_t v = 0;
        for (unsigned b = 0; b < 4; b++) {
            unsigned i = 4 * w + b;
            v |= (uint32_t)(i < len ? data[i] : 0) << (8 * b);
        }
        e[2 + w] = v;
    }
    FDCAN_TXBAR = 1u << put;
    return 0;
}

static void can_poll(void)
{
    uint32_t ir = FDCAN_IR;
    if (ir & (FDCAN_IR_PEA | FDCAN_IR_PED | FDCAN_IR_RF0L)) {
        FDCAN_IR = ir & (FDCAN_IR_PEA | FDCAN_IR_PED | FDCAN_IR_RF0L);
        bridge_can_rx(&br, 0, false, true, 0, 0, now_us());   /* a bus error: as an error frame */
    }
    for (unsigned guard = 0; guard < 3; guard++) {           /* the FIFO holds 3 */
        uint32_t s = FDCAN_RXF0S;
        if (FDCAN_RXF0S_FILL(s) == 0)
            return;
        unsigned get = FDCAN_RXF0S_GET(s);
        const volatile uint32_t *e = (const volatile uint32_t *)(SRAMCAN_F0 + get * SRAMCAN_ELEMENT);
        uint32_t r0 = e[0], r1 = e[1];
        uint8_t len = len_of((uint8_t)((r1 >> FDCAN_E1_DLC_SHIFT) & 0xFu));
        uint8_t data[64];
        for (unsigned i = 0; i < len; i++)
            data[i] = (uint8_t)(e[2 + i / 4] >> (8 * (i % 4)));
        FDCAN_RXF0A = get;
        bridge_can_rx(&br, (r0 >> FDCAN_E0_STDID_SHIFT) & 0x7FFu, (r0 & FDCAN_E0_XTD) != 0, false, data, len, now_us());
    }
}

/* ---- USART1: interrupt-fed receive ring, polled transmit ---- */
static volatile uint8_t rx_ring[256];
static volatile uint8_t rx_head, rx_tail;

void usart1_irq(void)
{
    uint32_t isr = USART_ISR(USART1_BASE);
    if (isr & USART_ISR_ORE)
        USART_ICR(USART1_BASE) = USART_ICR_ORECF;
    while (USART_ISR(USART1_BASE) & USART_ISR_RXNE) {
        uint8_t b = (uint8_t)USART_RDR(USART1_BASE);
        uint8_t next = (uint8_t)(rx_head + 1u);
        if (next != rx_tail) {                            /* full: the byte is lost, a CRC error follows */
            rx_ring[rx_head] = b;
            rx_head = next;
        }
    }
}

static void uart_init(void)
{
    pin_af(UART_PORT, UART_TX_PIN, 7);
    pin_af(UART_PORT, UART_RX_PIN, 7);
    USART_BRR(USART1_BASE) = SYSCLK_HZ / UART_BAUD;   /* 2 Mbit/s 8N1 */
    USART_CR1(USART1_BASE) = USART_CR1_FIFOEN | USART_CR1_RXNEIE | USART_CR1_TE | USART_CR1_RE | USART_CR1_UE;
    NVIC_ISER(USART1_IRQN / 32u) = 1u << (USART1_IRQN % 32u);
}

int board_serial_send(const uint8_t *data, uint16_t len)
{
    for (uint16_t i = 0; i < len; i++) {   /* 30 bytes at 2 Mbit/s: 150 µs, inside the cycle */
        while (!(USART_ISR(USART1_BASE) & USART_ISR_TXE)) {
        }
        USART_TDR(USART1_BASE) = data[i];
    }
    return 0;
}

static void uart_poll(void)
{
    uint8_t chunk[64];
    uint32_t n = 0;
    while (rx_tail != rx_head && n < sizeof chunk) {
        chunk[n++] = rx_ring[rx_tail];
        rx_tail = (uint8_t)(rx_tail + 1u);
    }
    if (n)
        bridge_serial_rx(&br, chunk, n, now_us());
}

void board_event(enum bridge_event ev, uint32_t a, uint32_t b)
{
    (void)ev;
    (void)a;
    (void)b;
}

/* Faults of the MCU itself: the enable, the pump and the dump valve's solenoid off at once (one
 * write), then wait for the IWDG to reset it. */
void board_hard_fault(void)
{
    GPIO_BSRR(IO_PORT) = (1u << (AMP_ENABLE_PIN + 16)) | POWER_OFF_BSRR;
    for (;;) {
    }
}

int main(void)
{
    RCC_AHB2ENR |= RCC_AHB2ENR_GPIOA | RCC_AHB2ENR_GPIOB | RCC_AHB2ENR_GPIOC;
    io_init();                 /* the enable, pump and dump outputs are driven off before anything else runs */
    clock_init();
    timer_init();
    dac_init();
    adc_init();
    struct bridge_params p = {.transport = BRIDGE_TRANSPORT, .watchdog_us = BRIDGE_WATCHDOG_US,
                              .dac_bits = BP_DAC_BITS, .length_bits = BP_ADC_BITS, .pressure_bits = BP_ADC_BITS};
    bridge_init(&br, &p, now_us());
    if (p.transport == BRIDGE_SERIAL)
        uart_init();
    else
        can_init();
    iwdg_init();
    for (;;) {
        IWDG_KR = IWDG_KEY_RELOAD;
        if (p.transport == BRIDGE_SERIAL)
            uart_poll();
        else
            can_poll();
        bridge_tick(&br, now_us());
    }
}
