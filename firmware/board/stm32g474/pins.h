/* The reference board's pin map (docs/firmware.md, "Pin map"). */
#ifndef STM32G474_PINS_H
#define STM32G474_PINS_H

/* DAC: AD5676R on SPI1 (AF5), 24-bit frames, mode 1 */
#define DAC_SPI SPI1_BASE
#define DAC_SCK_PORT GPIOA_BASE /* PA5  SPI1_SCK  */
#define DAC_SCK_PIN 5
#define DAC_MOSI_PIN 7          /* PA7  SPI1_MOSI */
#define DAC_MISO_PIN 6          /* PA6  SPI1_MISO (readback, unused) */
#define DAC_SYNC_PIN 4          /* PA4  SYNC (chip select), GPIO */
#define DAC_LDAC_PIN 3          /* PA3  LDAC: pulse low to update all channels at once */

/* ADCs: three AD7606 on SPI2 (AF5), serial mode, 16-bit frames, one CONVST for all */
#define ADC_SPI SPI2_BASE
#define ADC_PORT GPIOB_BASE
#define ADC_SCK_PIN 13          /* PB13 SPI2_SCK */
#define ADC_MISO_PIN 14         /* PB14 SPI2_MISO <- DOUTA of the selected AD7606 */
#define ADC_CS0_PIN 0           /* PB0  CS of ADC 0: lengths 0-5, supply and return pressure */
#define ADC_CS1_PIN 1           /* PB1  CS of ADC 1: load pressures 0-5, two spare */
#define ADC_CS2_PIN 2           /* PB2  CS of ADC 2: oil temperature, five spare inputs */
#define ADC_CONVST_PIN 10       /* PB10 CONVST A+B of all three: one sampling instant */
#define ADC_BUSY_PIN 11         /* PB11 BUSY of the three, wired-OR (open drain buffers) */
#define ADC_RESET_PIN 5         /* PB5  RESET of all three */
/* the power unit's analog inputs (protocol v2), conditioned to the AD7606's ±10 V range */
#define ADC_SUPPLY_CHIP 0       /* ADC 0 channel 6: the supply pressure transducer */
#define ADC_SUPPLY_CH 6
#define ADC_OIL_CHIP 2          /* ADC 2 channel 0: the tank's oil temperature (PT100 transmitter) */
#define ADC_OIL_CH 0

/* digital I/O */
#define IO_PORT GPIOC_BASE
#define AMP_ENABLE_PIN 0        /* PC0  amplifier enable / enable relay, high = on, 10k pull-down */
#define ESTOP_PIN 1             /* PC1  e-stop loop sense via optocoupler: high = loop closed */
#define SUPPLY_OK_PIN 2         /* PC2  supply pressure switch via optocoupler: high = pressure OK */
/* the power unit (protocol v2): two low-side solenoid drivers, each with a 10k pull-down on its gate
 * so that a reset or dead MCU de-energises both (the pump stops, the dump valve opens) */
#define PUMP_RUN_PIN 3          /* PC3  pump contactor coil: high = run */
#define DUMP_CLOSE_PIN 4        /* PC4  dump valve solenoid: high = energised = valve held closed */
/* the safety chain's contacts via optocouplers, each high in its healthy state (pull-downs: a broken
 * wire reads unsafe) */
#define GATE_PIN 5              /* PC5  gate / door interlock: high = closed */
#define RUN_KEY_PIN 6           /* PC6  maintenance key: high = RUN */
#define PUMP_FB_PIN 7           /* PC7  pump contactor auxiliary contact: high = pulled in */
#define FILTER_OK_PIN 8         /* PC8  filter differential-pressure switch: high = not clogged */
#define OIL_TEMP_OK_PIN 9       /* PC9  tank thermostat: high = below its switch temperature */
#define LED_PIN 13              /* PC13 status LED */

/* transports */
#define CAN_PORT GPIOB_BASE     /* PB8 FDCAN1_RX, PB9 FDCAN1_TX (AF9): PA11/PA12 stay free for USB DFU */
#define CAN_RX_PIN 8
#define CAN_TX_PIN 9
#define UART_PORT GPIOA_BASE    /* PA9 USART1_TX, PA10 USART1_RX (AF7) */
#define UART_TX_PIN 9
#define UART_RX_PIN 10

#endif
