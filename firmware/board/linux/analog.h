/* The linux board's analog side: the rig's front end (D/A codes out, A/D codes and digital inputs
 * in) is a Python process running the plant in real time (sim_backend/analog_frontend.py), reached
 * over a UNIX SOCK_SEQPACKET socket. Messages (little-endian), first byte the kind:
 *   board -> front end: 'O' enable u8, 6 x u16 D/A codes | 'S' sample request | 'R' ready
 *                       'P' pump run u8, dump closed u8 (the power unit's outputs; the first one hands
 *                       them to the firmware: before, the rig's power unit is not the bridge's)
 *                       'T' state (reply to 'Q') | 'V' event text | 'W' stall: f64 start, f64 length s
 *   front end -> board: 'H' length bits u8, pressure bits u8, D/A bits u8 (first, once)
 *                       'A' inputs u8 (board.h BOARD_IN_*), 6 x u16 lengths, 6 x u16 pressures,
 *                       u16 supply pressure, u16 oil temperature (reply to 'S')
 *   'I' inputs u8 | 'F' fault (faults.h) | 'Q' state query | 'X' stop */
#ifndef ANALOG_H
#define ANALOG_H

#define AN_OUTPUTS 'O'
#define AN_POWER 'P'
#define AN_SAMPLE 'S'
#define AN_READY 'R'
#define AN_STATE 'T'
#define AN_EVENT 'V'
#define AN_STALL 'W'
#define AN_HELLO 'H'
#define AN_ADC 'A'
#define AN_INPUTS 'I'
#define AN_FAULT 'F'
#define AN_QUERY 'Q'
#define AN_STOP 'X'

#endif
