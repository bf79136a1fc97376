/* A board for tests: records what the core does to its outputs and the frames it sends, and
 * serves settable samples and inputs. Also the entry points of libbridgecore.so (ctypes). */
#ifndef BOARD_TEST_H
#define BOARD_TEST_H

#include <stdint.h>

#include "bridge.h"

#define TB_MAX_FRAMES 256
#define TB_MAX_OPS 256
#define TB_SERIAL_MAX 4096

/* the log of output operations, in order: 'e' enable off, 'E' enable on, 'D' D/A write,
 * 'p' power outputs both off (pump off, dump valve open), 'P' power outputs with one energised */
extern char tb_ops[TB_MAX_OPS + 1];
extern unsigned tb_n_ops;
extern uint16_t tb_dac[BP_VALVES];
extern int tb_amp;
extern int tb_pump, tb_dump;   /* the power outputs as last written (-1: never) */

extern struct bp_can_frame tb_frames[TB_MAX_FRAMES];
extern unsigned tb_n_frames;
extern uint8_t tb_serial[TB_SERIAL_MAX];
extern unsigned tb_n_serial;
extern struct board_sample tb_sample;
extern uint32_t tb_inputs;
extern unsigned tb_events[8];
extern struct bridge tb_bridge;

void tb_clear(void);
void tb_reset(int transport, uint32_t watchdog_us, int dac_bits, int length_bits, int pressure_bits, uint32_t now);

#endif
