/* Unit tests of the portable core on the test board (board_test.c), on a manual clock. Built and
 * run by `make -C firmware check` (host, ASan + UBSan) and, cross-built, on qemu-system-arm. */
#include <stdio.h>
#include <string.h>

#include "board_test.h"
#include "bridge.h"
#include "proto.h"
#include "wire.h"

static int failures, checks;

#define CHECK(cond)                                                          \
    do {                                                                     \
        checks++;                                                            \
        if (!(cond)) {                                                       \
            failures++;                                                      \
            printf("FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);           \
        }                                                                    \
    } while (0)

static void test_crc(void)
{
    const uint8_t v[] = "123456789";
    CHECK(crc16_ccitt(v, 9, 0xFFFF) == 0x29B1);   /* the CRC catalogue's check value */
    CHECK(crc16_ccitt(v, 0, 0xFFFF) == 0xFFFF);
    const uint8_t a[] = {0x01, 0x02};
    CHECK(crc16_ccitt(a + 1, 1, crc16_ccitt(a, 1, 0xFFFF)) == crc16_ccitt(a, 2, 0xFFFF));   /* incremental */
}

static int cobs_case(const uint8_t *in, size_t n, const uint8_t *want, size_t wn)
{
    uint8_t enc[300], dec[300];
    size_t m = cobs_encode(in, n, enc);
    if (m != wn || memcmp(enc, want, wn) != 0)
        return 0;
    int d = cobs_decode(enc, m, dec);
    return d == (int)n && memcmp(dec, in, n) == 0;
}

static void test_cobs(void)
{
    /* the vectors of Cheshire & Baker's paper, as Wikipedia lists them */
    CHECK(cobs_case((const uint8_t[]){0x00}, 1, (const uint8_t[]){0x01, 0x01}, 2));
    CHECK(cobs_case((const uint8_t[]){0x00, 0x00}, 2, (const uint8_t[]){0x01, 0x01, 0x01}, 3));
    CHECK(cobs_case((const uint8_t[]){0x00, 0x11, 0x00}, 3, (const uint8_t[]){0x01, 0x02, 0x11, 0x01}, 4));
    CHECK(cobs_case((const uint8_t[]){0x11, 0x22, 0x00, 0x33}, 4, (const uint8_t[]){0x03, 0x11, 0x22, 0x02, 0x33}, 5));
    CHECK(cobs_case((const uint8_t[]){0x11, 0x22, 0x33, 0x44}, 4, (const uint8_t[]){0x05, 0x11, 0x22, 0x33, 0x44}, 5));
    CHECK(cobs_case((const uint8_t[]){0x11, 0x00, 0x00, 0x00}, 4, (const uint8_t[]){0x02, 0x11, 0x01, 0x01, 0x01}, 5));
    uint8_t in[255], want[257];
    for (int i = 0; i < 254; i++)
        in[i] = (uint8_t)(i + 1);                  /* 01 .. FE: one full block */
    want[0] = 0xFF;
    memcpy(want + 1, in, 254);
    want[255] = 0x01;
    CHECK(cobs_case(in, 254, want, 256));
    uint8_t out[8];
    CHECK(cobs_decode((const uint8_t[]){0x03, 0x11}, 2, out) < 0);         /* a block past the end */
    CHECK(cobs_decode((const uint8_t[]){0x02, 0x00}, 2, out) < 0);         /* a zero inside */
    CHECK(cobs_decode(out, 0, out) < 0);                                   /* empty */
}

static void test_bits(void)
{
    uint8_t b[8] = {0};
    put_bits(b, 12, 12, 0xABC);
    put_bits(b, 0, 8, 0x5A);
    CHECK(b[0] == 0x5A && b[1] == 0xC0 && b[2] == 0xAB);
    CHECK(get_bits(b, 12, 12) == 0xABC && get_bits(b, 0, 8) == 0x5A && get_bits(b, 8, 4) == 0);
    put_bits(b, 16, 48, 0x123456789ABCull);
    CHECK(get_bits(b, 16, 48) == 0x123456789ABCull);
}

/* ---- the bridge on a manual clock ---- */
/* A message body of n bytes (room for its CRC after it): sealed, framed, and fed to the bridge. */
static void rx_sealed(uint8_t *body, size_t n, uint32_t now)
{
    uint8_t out[64];
    uint16_t crc = crc16_ccitt(body, n, 0xFFFF);
    body[n] = (uint8_t)(crc >> 8);
    body[n + 1] = (uint8_t)crc;
    size_t m = cobs_encode(body, n + 2, out);
    out[m++] = 0;
    bridge_serial_rx(&tb_bridge, out, (uint32_t)m, now);
}

static void serial_cmd_flags(uint16_t seq, uint8_t flags, uint16_t code, uint32_t now)
{
    uint8_t body[BP_SER_COMMAND_SIZE + 2];
    body[0] = BP_SER_COMMAND_TYPE;
    put_u16(&body[BP_SER_COMMAND_SEQ_OFF], seq);
    body[BP_SER_COMMAND_FLAGS_OFF] = flags;
    for (unsigned k = 0; k < 6; k++)
        put_u16(&body[BP_SER_COMMAND_CODE_OFF + 2 * k], (uint16_t)(code + k));
    rx_sealed(body, BP_SER_COMMAND_SIZE, now);
}

static void serial_cmd(uint16_t seq, int enable, uint16_t code, uint32_t now)
{
    serial_cmd_flags(seq, enable ? BP_CMD_ENABLE : 0, code, now);
}

static void serial_config(uint16_t watchdog_ms_x10, uint8_t version, uint32_t now)
{
    uint8_t body[BP_SER_CONFIG_SIZE + 2];
    body[0] = BP_SER_CONFIG_TYPE;
    put_u16(&body[BP_SER_CONFIG_WATCHDOG_MS_X10_OFF], watchdog_ms_x10);
    body[BP_SER_CONFIG_VERSION_OFF] = version;
    rx_sealed(body, BP_SER_CONFIG_SIZE, now);
}

/* Decode the serial bytes the bridge sent, frame by frame: the newest feedback's flags (and seq), the
 * newest FEEDBACK_V2's power byte and supply code (-1: none), and the number of frames of `type`. */
static int scan_serial(uint8_t type, unsigned *count, uint16_t *seq, int *power, uint16_t *supply)
{
    int flags = -1;
    size_t start = 0;
    *count = 0;
    if (power)
        *power = -1;
    for (size_t i = 0; i < tb_n_serial; i++) {
        if (tb_serial[i] != 0)
            continue;
        uint8_t raw[64];
        int n = cobs_decode(tb_serial + start, i - start, raw);
        if (n > 0 && raw[0] == type)
            ++*count;
        if (n > 0 && (raw[0] == BP_SER_FEEDBACK_TYPE || raw[0] == BP_SER_FEEDBACK_V2_TYPE)) {
            flags = raw[BP_SER_FEEDBACK_FLAGS_OFF];
            if (seq)
                *seq = get_u16(&raw[BP_SER_FEEDBACK_SEQ_OFF]);
        }
        if (n > 0 && raw[0] == BP_SER_FEEDBACK_V2_TYPE && power) {
            *power = raw[BP_SER_FEEDBACK_V2_POWER_OFF];
            if (supply)
                *supply = get_u16(&raw[BP_SER_FEEDBACK_V2_SUPPLY_PRESSURE_OFF]);
        }
        start = i + 1;
    }
    return flags;
}

/* the newest serial feedback's flags byte, or -1 */
static int last_feedback_flags(uint16_t *seq)
{
    unsigned c;
    return scan_serial(BP_SER_FEEDBACK_TYPE, &c, seq, NULL, NULL);
}

static unsigned count_serial_type(uint8_t type)
{
    unsigned c;
    scan_serial(type, &c, NULL, NULL, NULL);
    return c;
}

static void test_watchdog_manual_clock(void)
{
    const uint32_t t0 = 0xFFFFF000u;   /* the clock wraps during the test */
    tb_reset(BRIDGE_SERIAL, 5000, 12, 16, 16, t0);
    CHECK(tb_amp == 0 && tb_dac[0] == 2048 && strcmp(tb_ops, "") == 0);
    serial_cmd(1, 1, 3000, t0);
    CHECK(tb_bridge.enabled && tb_amp == 1 && tb_dac[0] == 3000 && tb_dac[5] == 3005);
    CHECK(strcmp(tb_ops, "DE") == 0);             /* codes first, then the enable */
    uint16_t seq = 0;
    CHECK(last_feedback_flags(&seq) == BP_FLAG_VALVES_ENABLED && seq == 1);
    bridge_tick(&tb_bridge, t0 + 4999);
    bridge_tick(&tb_bridge, t0 + 5000);
    CHECK(!tb_bridge.tripped && tb_amp == 1);     /* "more than" the watchdog time */
    CHECK(bridge_next_deadline_us(&tb_bridge, t0 + 5000) <= 100 + 1);
    tb_clear();
    bridge_tick(&tb_bridge, t0 + 5001);
    CHECK(tb_bridge.tripped && tb_bridge.watchdog_trips == 1 && tb_amp == 0 && tb_dac[0] == 2048 && tb_dac[5] == 2048);
    CHECK(strncmp(tb_ops, "eD", 2) == 0);         /* the one shutdown path: enable off first */
    CHECK(tb_events[EV_WATCHDOG_TRIP] == 1 && tb_events[EV_SHUTDOWN] == 1);
    bridge_tick(&tb_bridge, t0 + 90000);
    CHECK(tb_bridge.watchdog_trips == 1);         /* latched, counted once */
    tb_clear();
    serial_cmd(2, 1, 3000, t0 + 91000);           /* an enable is refused while latched */
    CHECK(!tb_bridge.enabled && tb_amp == 0 && tb_dac[0] == 2048);
    CHECK(last_feedback_flags(NULL) == BP_FLAG_BRIDGE_WATCHDOG);
    tb_clear();
    serial_cmd(3, 0, 3000, t0 + 92000);           /* the host acknowledges: re-armed */
    CHECK(!tb_bridge.tripped && last_feedback_flags(NULL) == 0 && tb_events[EV_REARMED] == 1);
    bridge_tick(&tb_bridge, t0 + 200000);
    CHECK(!tb_bridge.tripped);                    /* disabled: nothing to guard */
    serial_cmd(4, 1, 1000, t0 + 201000);
    CHECK(tb_bridge.enabled && tb_dac[0] == 1000 && tb_amp == 1);
    bridge_tick(&tb_bridge, t0 + 206002);
    CHECK(tb_bridge.tripped && tb_bridge.watchdog_trips == 2 && tb_amp == 0);   /* and trips again */
}

static void test_heartbeat_and_config(void)
{
    tb_reset(BRIDGE_SERIAL, 5000, 12, 16, 16, 0);
    for (uint32_t t = 0; t <= 100000; t += 1000)
        bridge_tick(&tb_bridge, t);
    CHECK(count_serial_type(BP_SER_STATUS_TYPE) == 11);   /* at 0, 10, ..., 100 ms */
    tb_clear();
    bridge_tick(&tb_bridge, 500000);                      /* after a gap: one, not a burst */
    bridge_tick(&tb_bridge, 500001);
    CHECK(count_serial_type(BP_SER_STATUS_TYPE) == 1);
    /* a config of another version is refused: BRIDGE_FAULT, valves kept off */
    tb_clear();
    serial_config(200, BP_VERSION + 1, 600000);
    CHECK(tb_bridge.faulted && tb_events[EV_CONFIG_REFUSED] == 1 && count_serial_type(BP_SER_STATUS_TYPE) == 1);
    CHECK(tb_bridge.p.watchdog_us == 5000);
    serial_cmd(9, 1, 3000, 601000);
    CHECK(!tb_bridge.enabled && tb_amp == 0 && (last_feedback_flags(NULL) & BP_FLAG_BRIDGE_FAULT));
    serial_config(200, BP_VERSION, 602000);   /* a version it speaks: accepted, watchdog set */
    CHECK(!tb_bridge.faulted && tb_bridge.p.watchdog_us == 20000);
    serial_cmd(10, 1, 3000, 603000);
    CHECK(tb_bridge.enabled && tb_amp == 1);
}

static void test_sample_flags_and_resync(void)
{
    tb_reset(BRIDGE_SERIAL, 5000, 12, 16, 16, 0);
    tb_inputs = BOARD_IN_ESTOP | BOARD_IN_SUPPLY_LOW;
    serial_cmd(7, 0, 2048, 1000);
    CHECK(last_feedback_flags(NULL) == (BP_FLAG_ESTOP | BP_FLAG_SUPPLY_LOW));
    tb_inputs = 0;
    tb_sample.length[4] = 0xFFFF;                 /* an input at its rail */
    tb_clear();
    serial_cmd(8, 0, 2048, 2000);
    CHECK(last_feedback_flags(NULL) == BP_FLAG_SENSOR_FAULT);
    tb_sample.length[4] = 1234;
    /* garbage without a delimiter, longer than a frame: one framing error, then resynchronised */
    uint8_t junk[100];
    memset(junk, 0x55, sizeof junk);
    uint32_t errors = tb_bridge.frame_errors;
    bridge_serial_rx(&tb_bridge, junk, sizeof junk, 3000);
    serial_cmd(9, 0, 2048, 3000);                 /* its first delimiter ends the garbage ... */
    serial_cmd(10, 0, 2048, 3000);                /* ... and the next frame is whole */
    uint16_t seq = 0;
    CHECK(tb_bridge.frame_errors == errors + 1 && last_feedback_flags(&seq) == 0 && seq == 10);
    CHECK(tb_bridge.commands == 3);
}

/* the newest serial FEEDBACK_V2's power byte (and supply code), or -1 */
static int last_power(uint16_t *supply)
{
    unsigned c;
    int power;
    scan_serial(BP_SER_FEEDBACK_V2_TYPE, &c, NULL, &power, supply);
    return power;
}

static void test_v2_power_unit(void)
{
    const uint8_t POWER = BP_CMD_PUMP_RUN | BP_CMD_DUMP_CLOSE;
    tb_reset(BRIDGE_SERIAL, 5000, 12, 16, 16, 0);
    /* v1 (from reset): a command with a power output is invalid, nothing is applied or answered */
    uint32_t errors = tb_bridge.frame_errors;
    serial_cmd_flags(1, BP_CMD_ENABLE | BP_CMD_PUMP_RUN, 3000, 1000);
    CHECK(tb_bridge.frame_errors == errors + 1 && tb_bridge.commands == 0 && !tb_bridge.enabled && tb_pump == -1);
    CHECK(tb_events[EV_COMMAND_REFUSED] == 1 && last_feedback_flags(NULL) == -1);
    serial_cmd(2, 1, 3000, 1000);                 /* v1 shuts down as before: the power outputs are not its */
    tb_clear();
    bridge_tick(&tb_bridge, 7000);
    CHECK(tb_bridge.tripped && strcmp(tb_ops, "eD") == 0 && tb_pump == -1);
    serial_cmd(3, 0, 2048, 8000);
    /* v2: accepted; the bridge takes over the outputs, de-energised (pump off, dump valve open) */
    tb_clear();
    serial_config(50, 2, 9000);
    CHECK(tb_bridge.version == 2 && !tb_bridge.faulted && tb_pump == 0 && tb_dump == 0 && strcmp(tb_ops, "p") == 0);
    tb_inputs = BOARD_IN_GATE_CLOSED | BOARD_IN_RUN_KEY | BOARD_IN_FILTER_OK | BOARD_IN_OIL_TEMP_OK;
    serial_cmd_flags(4, POWER, 2048, 10000);      /* pressurising: pump on, dump closed, valves disabled */
    CHECK(tb_pump == 1 && tb_dump == 1 && !tb_bridge.enabled && tb_bridge.armed);
    uint16_t supply = 0;
    CHECK(last_power(&supply) == (BP_POWER_ESTOP_LOOP_CLOSED | BP_POWER_GATE_CLOSED | BP_POWER_RUN_KEY |
                                  BP_POWER_FILTER_OK | BP_POWER_OIL_TEMP_OK | BP_POWER_OUT_PUMP_RUN |
                                  BP_POWER_OUT_DUMP_CLOSED) && supply == 40000);
    tb_inputs = BOARD_IN_ESTOP | BOARD_IN_PUMP_RUNNING;   /* a broken e-stop loop, the contactor in */
    serial_cmd_flags(5, POWER | BP_CMD_ENABLE, 3000, 11000);
    CHECK(last_power(NULL) == (BP_POWER_PUMP_RUNNING | BP_POWER_OUT_PUMP_RUN | BP_POWER_OUT_DUMP_CLOSED));
    CHECK(tb_bridge.enabled && tb_amp == 1);
    /* the watchdog: the host falls silent with everything energised; the outputs drop first */
    tb_clear();
    bridge_tick(&tb_bridge, 11000 + 5001);
    CHECK(tb_bridge.tripped && tb_amp == 0 && tb_pump == 0 && tb_dump == 0 && tb_dac[0] == 2048);
    CHECK(strcmp(tb_ops, "epD") == 0);            /* enable off, pump off and dump open, then the codes */
    serial_cmd_flags(6, POWER, 2048, 20000);      /* latched: asking for the pump is refused too */
    CHECK(tb_pump == 0 && tb_dump == 0 && (last_power(NULL) & (BP_POWER_OUT_PUMP_RUN | BP_POWER_OUT_DUMP_CLOSED)) == 0);
    serial_cmd_flags(7, 0, 2048, 21000);          /* every output off: re-armed */
    CHECK(!tb_bridge.tripped);
    serial_cmd_flags(8, POWER, 2048, 22000);
    CHECK(tb_pump == 1 && tb_dump == 1);
    bridge_tick(&tb_bridge, 22000 + 5001);        /* the pump alone arms the watchdog (valves off) */
    CHECK(tb_bridge.tripped && tb_pump == 0 && tb_dump == 0);
    serial_cmd_flags(9, 0, 2048, 30000);
    serial_cmd_flags(10, POWER, 2048, 31000);
    tb_clear();
    bridge_shutdown(&tb_bridge, SHUTDOWN_BOARD);  /* the one shutdown path: the same order */
    CHECK(strcmp(tb_ops, "epD") == 0 && tb_pump == 0 && tb_dump == 0);
    /* back to v1: a version without power outputs cannot hold them */
    serial_cmd_flags(11, POWER, 2048, 32000);
    serial_config(50, 1, 33000);
    CHECK(tb_bridge.version == 1 && tb_pump == 0 && tb_dump == 0);
    /* a version this bridge does not speak: refused, it keeps the one it spoke */
    serial_config(50, 2, 34000);
    serial_cmd_flags(12, POWER, 2048, 35000);
    serial_config(50, BP_VERSION + 1, 36000);
    CHECK(tb_bridge.faulted && tb_bridge.version == 2 && tb_pump == 0 && tb_dump == 0);
}

static void test_can_config_ack(void)
{
    tb_reset(BRIDGE_CAN, 5000, 12, 16, 16, 0);
    uint8_t cfg[4] = {0};
    put_bits(cfg, BP_CAN_CONFIG_WATCHDOG_MS_X10_OFF, 16, 500);
    put_bits(cfg, BP_CAN_CONFIG_VERSION_OFF, 8, 2);
    bridge_can_rx(&tb_bridge, BP_CAN_CONFIG_ID, false, false, cfg, 4, 0);
    CHECK(tb_n_frames == 2 && tb_frames[0].id == BP_CAN_STATUS_ID && tb_frames[1].id == BP_CAN_CONFIG_ACK_ID);
    CHECK(get_bits(tb_frames[1].data, BP_CAN_CONFIG_ACK_VERSION_OFF, 8) == 2 &&
          get_bits(tb_frames[1].data, BP_CAN_CONFIG_ACK_WATCHDOG_MS_X10_OFF, 16) == 500 &&
          get_bits(tb_frames[1].data, BP_CAN_CONFIG_ACK_REFUSED_OFF, 1) == 0);
    /* an odd seq: FB_POWER opens the feedback, three frames as in v1's busiest cycle */
    uint8_t v345[6] = {0}, v012[6] = {0};
    put_bits(v345, 0, 8, 5);
    put_bits(v012, 0, 8, 5);
    put_bits(v012, BP_CAN_CMD_V012_PUMP_RUN_OFF, 1, 1);
    tb_clear();
    bridge_can_rx(&tb_bridge, BP_CAN_CMD_V345_ID, false, false, v345, 6, 0);
    bridge_can_rx(&tb_bridge, BP_CAN_CMD_V012_ID, false, false, v012, 6, 0);
    CHECK(tb_pump == 1 && tb_dump == 0 && tb_n_frames == 3 && tb_frames[0].id == BP_CAN_FB_POWER_ID);
    CHECK(get_bits(tb_frames[0].data, BP_CAN_FB_POWER_POWER_OFF, 8) & BP_POWER_OUT_PUMP_RUN);
    put_bits(cfg, BP_CAN_CONFIG_VERSION_OFF, 8, BP_VERSION + 1);
    tb_clear();
    bridge_can_rx(&tb_bridge, BP_CAN_CONFIG_ID, false, false, cfg, 4, 0);
    CHECK(tb_n_frames == 2 && get_bits(tb_frames[1].data, BP_CAN_CONFIG_ACK_REFUSED_OFF, 1) == 1 &&
          get_bits(tb_frames[1].data, BP_CAN_CONFIG_ACK_VERSION_OFF, 8) == 2 && tb_pump == 0);
}

static void can_frame(uint32_t id, const uint8_t *d, uint8_t n, uint32_t now)
{
    bridge_can_rx(&tb_bridge, id, false, false, d, n, now);
}

static void test_can_sets(void)
{
    tb_reset(BRIDGE_CAN, 5000, 12, 16, 16, 0);
    uint8_t v345[6] = {0}, v012[6] = {0};
    put_bits(v345, 0, 8, 5);
    put_bits(v345, 12, 12, 100);
    put_bits(v012, 0, 8, 5);
    put_bits(v012, 8, 1, 1);
    put_bits(v012, 12, 12, 200);
    can_frame(BP_CAN_CMD_V012_ID, v012, 6, 0);    /* a closing frame without its first half */
    CHECK(tb_bridge.commands == 0 && tb_bridge.can_asm.incomplete == 1);
    can_frame(BP_CAN_CMD_V345_ID, v345, 6, 0);
    can_frame(BP_CAN_CMD_V012_ID, v012, 6, 0);
    CHECK(tb_bridge.commands == 1 && tb_dac[3] == 100 && tb_dac[0] == 200 && tb_amp == 1);
    /* the answer to seq 5 (5 % 4 == 1): no pressure frame, FB_L345 then FB_L012 */
    CHECK(tb_n_frames == 2 && tb_frames[0].id == BP_CAN_FB_L345_ID && tb_frames[1].id == BP_CAN_FB_L012_ID);
    can_frame(BP_CAN_CMD_V012_ID, v012, 6, 0);    /* a repeated closing frame: a duplicate */
    CHECK(tb_bridge.commands == 1 && tb_bridge.can_asm.duplicates == 1);
    uint32_t errors = tb_bridge.frame_errors;
    can_frame(BP_CAN_CMD_V012_ID, v012, 5, 0);    /* wrong length */
    can_frame(0x7E1, v012, 6, 0);                 /* an identifier of nobody */
    bridge_can_rx(&tb_bridge, 0, false, true, v012, 0, 0);   /* an error frame */
    CHECK(tb_bridge.frame_errors == errors + 3);
    can_frame(BP_CAN_FB_L012_ID, v012, 8, 0);     /* a bridge frame (looped back): ignored */
    CHECK(tb_bridge.frame_errors == errors + 3);
}

/* A digest of the frames of a fixed scenario on every transport: the host build and the cross-built
 * core (on qemu) must print the same. */
static uint16_t frames_digest(void)
{
    uint16_t d = 0xFFFF;
    for (int t = BRIDGE_SERIAL; t <= BRIDGE_CAN_FD; t++) {
        tb_reset(t, 5000, 12, 16, 16, 0);
        for (uint16_t seq = 0; seq < 6; seq++) {
            struct bp_feedback fb = {.seq = (uint16_t)(seq * 4099u), .flags = (uint8_t)(seq * 37u),
                                     .version = (uint8_t)(1u + (seq & 1u)), .power = (uint8_t)(seq * 53u),
                                     .supply = (uint16_t)(seq * 7001u), .oil_temperature = (uint16_t)(seq * 313u)};
            for (unsigned k = 0; k < BP_VALVES; k++) {
                fb.length[k] = (uint16_t)(seq * 1000u + k * 77u);
                fb.pressure[k] = (uint16_t)(65535u - seq * 999u - k);
            }
            if (t == BRIDGE_SERIAL) {
                uint8_t out[BP_SERIAL_OUT_MAX];
                size_t n = bp_serial_encode_feedback(&fb, out);
                d = crc16_ccitt(out, n, d);
            } else {
                struct bp_can_frame f[3];
                unsigned n = bp_can_encode_feedback(&fb, t == BRIDGE_CAN_FD, f);
                for (unsigned i = 0; i < n; i++) {
                    uint8_t hdr[3] = {(uint8_t)f[i].id, (uint8_t)(f[i].id >> 8), f[i].len};
                    d = crc16_ccitt(f[i].data, f[i].len, crc16_ccitt(hdr, 3, d));
                }
            }
        }
        serial_cmd(1, 1, 3000, 1000);   /* and what the bridge sends on its own: heartbeat, answers */
        bridge_tick(&tb_bridge, 30000);
        d = crc16_ccitt(tb_serial, tb_n_serial, d);
        for (unsigned i = 0; i < tb_n_frames; i++)
            d = crc16_ccitt(tb_frames[i].data, tb_frames[i].len, d);
    }
    return d;
}

int main(void)
{
    test_crc();
    test_cobs();
    test_bits();
    test_watchdog_manual_clock();
    test_heartbeat_and_config();
    test_sample_flags_and_resync();
    test_can_sets();
    test_v2_power_unit();
    test_can_config_ack();
    printf("frame digest 0x%04X\n", (unsigned)frames_digest());
    printf("%d checks, %d failed\n", checks, failures);
    return failures != 0;
}
