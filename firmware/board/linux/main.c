/* The linux board: the bridge firmware as an ordinary process (as Klipper's src/linux).
 *
 *   rtctl-bridge --analog SOCK (--serial LINK | --can GROUP --port N [--fd] | --socketcan IFACE [--fd])
 *                [--watchdog-ms MS] [--realtime PRIO] [--no-stall-discount]
 *
 * Serial: a pty from openpty(), raw, its slave linked at LINK (the host opens LINK). CAN: python-can's
 * udp_multicast bus (one msgpack datagram per frame), joined on GROUP:N; its own frames, looped back
 * by Linux, are dropped by their source port. Or SocketCAN on a can/vcan interface (a raw socket does
 * not receive its own frames). The analog side is the front end on SOCK (analog.h).
 *
 * Stalls: this process runs on a shared machine that freezes now and then, which a real bridge never
 * suffers. When a poll returns more than 1 ms later than it asked to, the board's clock skips the
 * excess (the core's watchdog does not count it), as sim_backend/bridge_emulator.py does; input that
 * arrived meanwhile is served before the timers run. --no-stall-discount turns this off. */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <pty.h>
#include <sched.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "analog.h"
#include "bridge.h"
#include "faults.h"
#include "msgpack_can.h"
#include "wire.h"

#define STALL_DISCOUNT_NS 1000000LL
#define MAX_DELAYED 256

static struct bridge br;
static int an_fd = -1;                      /* the analog front end */
static int ser_fd = -1, ser_slave = -1;     /* pty master, slave */
static int can_rx = -1, can_tx = -1;
static int can_family;
static bool socketcan;
static struct sockaddr_storage can_group;
static socklen_t can_group_len;
static uint16_t can_tx_port;
static char link_path[512];
static bool stall_discount = true;
static int64_t clock_skip_ns;               /* rig time skipped over this process's stalls */
static int64_t t_start_ns;
static uint32_t frames_sent, stalls;
static int64_t stalled_ns, max_stall_ns;
static struct fault fault;
static bool fault_from_first_cmd;
static bool first_cmd_seen;
static double first_cmd_s;
static bool amp_on;
static uint16_t dac[BP_VALVES];
static uint8_t inputs;
static bool query_pending, stop_now;
static volatile sig_atomic_t got_signal;

struct txframe {
    bool serial, err, fd;
    uint32_t id;
    uint8_t len;
    uint8_t data[BP_SERIAL_OUT_MAX > 64 ? BP_SERIAL_OUT_MAX : 64];
};

static struct {
    int64_t due_ns;
    struct txframe f;
} delayed[MAX_DELAYED];
static unsigned n_delayed;

static void die(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fputs("rtctl-bridge: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    if (link_path[0])
        unlink(link_path);
    exit(2);
}

static int64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* The board's clock: CLOCK_MONOTONIC less the stalls skipped. */
static int64_t board_ns(void) { return mono_ns() - clock_skip_ns; }
static uint32_t board_us(void) { return (uint32_t)(board_ns() / 1000); }
static double board_s(void) { return (double)(board_ns() - t_start_ns) * 1e-9; }

/* ---- the analog front end ---- */
static void an_send(const void *msg, size_t n)
{
    if (an_fd >= 0 && send(an_fd, msg, n, MSG_NOSIGNAL) < 0 && errno != EAGAIN)
        stop_now = true;
}

static void put32(uint8_t *p, uint32_t v) { memcpy(p, &v, 4); }

static void send_outputs(void)
{
    uint8_t m[2 + 2 * BP_VALVES];
    m[0] = AN_OUTPUTS;
    m[1] = amp_on;
    for (unsigned k = 0; k < BP_VALVES; k++)
        put_u16(&m[2 + 2 * k], dac[k]);
    an_send(m, sizeof m);
}

static void send_state(void)
{
    uint8_t m[5 + 4 * 8 + 3];
    m[0] = AN_STATE;
    m[1] = br.enabled;
    m[2] = br.tripped;
    m[3] = br.armed;
    m[4] = br.faulted;
    uint32_t v[8] = {br.commands, br.watchdog_trips, br.frame_errors, frames_sent, stalls,
                     (uint32_t)(stalled_ns / 1000), (uint32_t)(max_stall_ns / 1000), br.p.watchdog_us};
    for (int i = 0; i < 8; i++)
        put32(&m[5 + 4 * i], v[i]);
    m[37] = br.version;
    m[38] = br.pump_run;
    m[39] = br.dump_closed;
    an_send(m, sizeof m);
}

static void event_text(const char *fmt, ...)
{
    char m[200];
    m[0] = AN_EVENT;
    int n = snprintf(m + 1, sizeof m - 1, "%.4f ", board_s());
    va_list ap;
    va_start(ap, fmt);
    n += vsnprintf(m + 1 + n, sizeof m - 1 - (size_t)n, fmt, ap);
    va_end(ap);
    if (n > (int)sizeof m - 2)
        n = (int)sizeof m - 2;
    an_send(m, (size_t)n + 1);
}

static double get_f64(const uint8_t *p)
{
    double d;
    memcpy(&d, p, sizeof d);
    return d;
}

static void on_fault_msg(const uint8_t *m, ssize_t n)
{
    if (n < 1 + 1 + 8 * 4 + 4 + 1 || m[1] > F_CRASH)
        return;
    fault.mode = (enum fault_mode)m[1];
    fault.rate = get_f64(m + 2);
    fault.start_s = get_f64(m + 10);
    fault.duration_s = get_f64(m + 18);
    fault.delay_s = get_f64(m + 26);
    uint32_t seed;
    memcpy(&seed, m + 34, 4);
    fault.rng = 0x9E3779B97F4A7C15ull ^ seed;
    fault_from_first_cmd = m[38] == 0;
    fault.t0_set = !fault_from_first_cmd || first_cmd_seen;
    fault.t0_s = fault_from_first_cmd ? first_cmd_s : board_s();
}

/* Handle one front-end message other than an A/D answer. */
static void an_handle(const uint8_t *m, ssize_t n)
{
    switch (m[0]) {
    case AN_INPUTS: if (n >= 2) inputs = m[1]; break;
    case AN_FAULT: on_fault_msg(m, n); break;
    case AN_QUERY: query_pending = true; break;
    case AN_STOP: stop_now = true; break;
    default: break;
    }
}

static void an_drain(void)
{
    uint8_t m[128];
    for (;;) {
        ssize_t n = recv(an_fd, m, sizeof m, MSG_DONTWAIT);
        if (n == 0) {
            stop_now = true;   /* the front end is gone: so is the rig */
            return;
        }
        if (n < 0)
            return;
        an_handle(m, n);
    }
}

/* ---- board.h ---- */
void board_amp_enable(bool on)
{
    if (on == amp_on)
        return;
    amp_on = on;
    send_outputs();
}

void board_power_outputs(bool pump_run, bool dump_closed)
{
    uint8_t m[3] = {AN_POWER, pump_run, dump_closed};
    an_send(m, sizeof m);
}

void board_dac_write(const uint16_t codes[BP_VALVES])
{
    memcpy(dac, codes, sizeof dac);
    send_outputs();
}

void board_adc_sample(struct board_sample *out)
{
    uint8_t m[128] = {AN_SAMPLE};
    an_send(m, 1);
    int64_t t_end = mono_ns() + 2000000000LL;
    while (!stop_now) {
        struct pollfd p = {an_fd, POLLIN, 0};
        int64_t left = (t_end - mono_ns()) / 1000000;
        if (left <= 0 || poll(&p, 1, (int)left) <= 0)
            break;
        ssize_t n = recv(an_fd, m, sizeof m, 0);
        if (n <= 0) {
            stop_now = true;
            break;
        }
        if (m[0] == AN_ADC && n >= 2 + 4 * BP_VALVES + 4) {
            inputs = m[1];
            for (unsigned k = 0; k < BP_VALVES; k++) {
                out->length[k] = get_u16(&m[2 + 2 * k]);
                out->pressure[k] = get_u16(&m[2 + 2 * BP_VALVES + 2 * k]);
            }
            out->supply = get_u16(&m[2 + 4 * BP_VALVES]);
            out->oil_temperature = get_u16(&m[4 + 4 * BP_VALVES]);
            return;
        }
        an_handle(m, n);
    }
    memset(out, 0, sizeof *out);   /* no answer: the inputs read at a rail (a sensor fault) */
}

uint32_t board_inputs(void) { return inputs; }

static int raw_send(const struct txframe *f)
{
    frames_sent++;
    if (f->serial)
        return write(ser_fd, f->data, f->len) == (ssize_t)f->len ? 0 : -1;
    if (socketcan) {
        struct canfd_frame cf;
        memset(&cf, 0, sizeof cf);
        cf.can_id = f->err ? (CAN_ERR_FLAG | (f->id & CAN_SFF_MASK)) : (f->id & CAN_SFF_MASK);
        cf.len = f->len;
        cf.flags = f->fd ? CANFD_BRS : 0;
        memcpy(cf.data, f->data, f->len);
        size_t n = f->fd ? CANFD_MTU : CAN_MTU;
        return write(can_rx, &cf, n) == (ssize_t)n ? 0 : -1;
    }
    struct mp_can_msg m = {0};
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    m.timestamp = (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
    m.arbitration_id = f->id;
    m.is_error_frame = f->err;
    m.is_fd = m.bitrate_switch = f->fd;
    m.dlc = m.len = f->len;
    memcpy(m.data, f->data, f->len);
    uint8_t out[MP_CAN_MAX];
    size_t n = mp_can_pack(&m, out);
    return sendto(can_tx, out, n, 0, (struct sockaddr *)&can_group, can_group_len) == (ssize_t)n ? 0 : -1;
}

/* Re-seal a serial frame's body (the fault manglers build a valid frame of the wrong kind). */
static void reseal(struct txframe *f, const uint8_t *body, size_t n)
{
    uint8_t b[BP_SERIAL_MAX_FRAME + 2];
    memcpy(b, body, n);
    uint16_t crc = crc16_ccitt(b, n, 0xFFFF);
    b[n] = (uint8_t)(crc >> 8);
    b[n + 1] = (uint8_t)crc;
    size_t m = cobs_encode(b, n + 2, f->data);
    f->data[m] = 0;
    f->len = (uint8_t)(m + 1);
}

static int faulty_send(struct txframe *f)
{
    if (!fault_hits(&fault, board_s()))
        return raw_send(f);
    uint8_t raw[BP_SERIAL_MAX_FRAME];
    int n;
    switch (fault.mode) {
    case F_DELAY:
        if (n_delayed < MAX_DELAYED) {
            delayed[n_delayed].due_ns = board_ns() + (int64_t)(fault.delay_s * 1e9);
            delayed[n_delayed++].f = *f;
        }
        return 0;
    case F_DUPLICATE:
        raw_send(f);
        return raw_send(f);
    case F_CORRUPT:
        if (f->serial) {
            unsigned k = f->len / 2u;
            f->data[k] ^= (f->data[k] ^ 0x10u) ? 0x10u : 0x20u;   /* never a delimiter */
        } else {
            f->err = true;
            f->len = 0;
            f->fd = false;
        }
        return raw_send(f);
    case F_WRONG_LENGTH:
        if (f->serial) {       /* one byte longer, with a valid CRC */
            n = cobs_decode(f->data, f->len - 1u, raw);
            if (n < 3)
                return raw_send(f);
            raw[n - 2] = 0x55;
            reseal(f, raw, (size_t)n - 1);
        } else {
            f->len--;
        }
        return raw_send(f);
    case F_WRONG_ID:
        if (f->serial) {
            n = cobs_decode(f->data, f->len - 1u, raw);
            if (n < 3)
                return raw_send(f);
            raw[0] = 0x7F;
            reseal(f, raw, (size_t)n - 2);
        } else {
            f->id = 0x7E0u | (f->id & 0xFu);
        }
        return raw_send(f);
    default:   /* drop, silent, crash: nothing goes out */
        return 0;
    }
}

int board_can_send(uint32_t id, const uint8_t *data, uint8_t len, bool fd)
{
    struct txframe f = {.serial = false, .fd = fd, .id = id, .len = len};
    memcpy(f.data, data, len);
    return faulty_send(&f);
}

int board_serial_send(const uint8_t *data, uint16_t len)
{
    struct txframe f = {.serial = true, .len = (uint8_t)len};
    memcpy(f.data, data, len);
    return faulty_send(&f);
}

void board_event(enum bridge_event ev, uint32_t a, uint32_t b)
{
    switch (ev) {
    case EV_WATCHDOG_TRIP:
        event_text("watchdog: no command for %.1f ms (limit %g ms): valves nulled and disabled%s", a * 1e-3, b * 1e-3,
                   br.version >= 2 ? ", pump off, dump valve open" : "");
        break;
    case EV_REARMED: event_text("watchdog re-armed by a disabled command"); break;
    case EV_CONFIG: event_text("config: watchdog %g ms, protocol v%u", a * 1e-3, (unsigned)b); break;
    case EV_COMMAND_REFUSED:
        event_text("command %u refused: power-unit outputs in protocol v%u", (unsigned)a, (unsigned)b);
        break;
    case EV_CONFIG_REFUSED:
        event_text("config refused: protocol version %u, this bridge speaks %u to %u", (unsigned)a,
                   (unsigned)BP_VERSION_MIN, (unsigned)b);
        break;
    case EV_SHUTDOWN:
        event_text("shutdown (reason %u): amplifiers disabled, valves nulled%s", (unsigned)a,
                   br.version >= 2 ? ", pump off, dump valve open" : "");
        break;
    }
}

/* ---- transports ---- */
static void open_serial(const char *path)
{
    char name[256];
    if (openpty(&ser_fd, &ser_slave, name, NULL, NULL) < 0)
        die("openpty: %s", strerror(errno));
    struct termios t;
    for (int i = 0; i < 2; i++) {
        int fd = i ? ser_slave : ser_fd;
        tcgetattr(fd, &t);
        cfmakeraw(&t);
        tcsetattr(fd, TCSANOW, &t);
    }
    fcntl(ser_fd, F_SETFL, fcntl(ser_fd, F_GETFL) | O_NONBLOCK);
    char tmp[600];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    unlink(tmp);
    if (symlink(name, tmp) < 0 || rename(tmp, path) < 0)
        die("cannot link %s to the pty %s: %s", path, name, strerror(errno));
    snprintf(link_path, sizeof link_path, "%s", path);
}

static void open_can(const char *group, int port)
{
    struct sockaddr_in *g4 = (struct sockaddr_in *)&can_group;
    struct sockaddr_in6 *g6 = (struct sockaddr_in6 *)&can_group;
    memset(&can_group, 0, sizeof can_group);
    if (inet_pton(AF_INET, group, &g4->sin_addr) == 1) {
        can_family = AF_INET;
        g4->sin_family = AF_INET;
        g4->sin_port = htons((uint16_t)port);
        can_group_len = sizeof *g4;
    } else if (inet_pton(AF_INET6, group, &g6->sin6_addr) == 1) {
        can_family = AF_INET6;
        g6->sin6_family = AF_INET6;
        g6->sin6_port = htons((uint16_t)port);
        can_group_len = sizeof *g6;
    } else {
        die("--can %s is not an IPv4 or IPv6 multicast group", group);
    }
    int one = 1, ttl = 1;
    can_rx = socket(can_family, SOCK_DGRAM | SOCK_NONBLOCK, 0);
    can_tx = socket(can_family, SOCK_DGRAM, 0);
    if (can_rx < 0 || can_tx < 0)
        die("socket: %s", strerror(errno));
    setsockopt(can_rx, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    setsockopt(can_rx, SOL_SOCKET, SO_REUSEPORT, &one, sizeof one);
    struct sockaddr_storage any;
    memset(&any, 0, sizeof any);
    if (can_family == AF_INET) {
        struct sockaddr_in *a = (struct sockaddr_in *)&any;
        a->sin_family = AF_INET;
        a->sin_port = htons((uint16_t)port);
        if (bind(can_rx, (struct sockaddr *)a, sizeof *a) < 0)
            die("bind udp port %d: %s", port, strerror(errno));
        struct ip_mreq mr = {.imr_multiaddr = g4->sin_addr, .imr_interface.s_addr = htonl(INADDR_ANY)};
        if (setsockopt(can_rx, IPPROTO_IP, IP_ADD_MEMBERSHIP, &mr, sizeof mr) < 0)
            die("join %s: %s", group, strerror(errno));
        setsockopt(can_tx, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl);
    } else {
        struct sockaddr_in6 *a = (struct sockaddr_in6 *)&any;
        a->sin6_family = AF_INET6;
        a->sin6_port = htons((uint16_t)port);
        if (bind(can_rx, (struct sockaddr *)a, sizeof *a) < 0)
            die("bind udp port %d: %s", port, strerror(errno));
        struct ipv6_mreq mr = {.ipv6mr_multiaddr = g6->sin6_addr, .ipv6mr_interface = 0};
        if (setsockopt(can_rx, IPPROTO_IPV6, IPV6_JOIN_GROUP, &mr, sizeof mr) < 0)
            die("join %s: %s", group, strerror(errno));
        setsockopt(can_tx, IPPROTO_IPV6, IPV6_MULTICAST_HOPS, &ttl, sizeof ttl);
    }
    /* the sending socket has a port of its own: how this board knows its echoes */
    struct sockaddr_storage me;
    socklen_t ml = sizeof me;
    memset(&me, 0, sizeof me);
    me.ss_family = (sa_family_t)can_family;
    if (bind(can_tx, (struct sockaddr *)&me, can_family == AF_INET ? sizeof(struct sockaddr_in)
                                                                  : sizeof(struct sockaddr_in6)) < 0 ||
        getsockname(can_tx, (struct sockaddr *)&me, &ml) < 0)
        die("udp send socket: %s", strerror(errno));
    can_tx_port = ntohs(can_family == AF_INET ? ((struct sockaddr_in *)&me)->sin_port
                                              : ((struct sockaddr_in6 *)&me)->sin6_port);
}

static void note_first_command(void);

static void open_socketcan(const char *iface)
{
    int one = 1;
    can_err_mask_t errs = CAN_ERR_MASK;
    can_rx = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK, CAN_RAW);
    if (can_rx < 0)
        die("socketcan %s: %s", iface, strerror(errno));
    struct sockaddr_can a = {.can_family = AF_CAN, .can_ifindex = (int)if_nametoindex(iface)};
    if (a.can_ifindex == 0)
        die("socketcan %s: no such interface", iface);
    setsockopt(can_rx, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &one, sizeof one);
    setsockopt(can_rx, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &errs, sizeof errs);   /* bus errors count */
    if (bind(can_rx, (struct sockaddr *)&a, sizeof a) < 0)
        die("socketcan %s: %s", iface, strerror(errno));
    socketcan = true;
}

static void drain_socketcan(void)
{
    for (;;) {
        struct canfd_frame cf;
        ssize_t n = read(can_rx, &cf, sizeof cf);
        if (n != (ssize_t)CAN_MTU && n != (ssize_t)CANFD_MTU)
            return;
        uint8_t len = cf.len > 64 ? 64 : cf.len;
        bridge_can_rx(&br, cf.can_id & CAN_EFF_MASK, (cf.can_id & CAN_EFF_FLAG) != 0, (cf.can_id & CAN_ERR_FLAG) != 0,
                      cf.data, len, board_us());
        note_first_command();
    }
}

static void note_first_command(void)
{
    if (!first_cmd_seen && br.commands > 0) {
        first_cmd_seen = true;
        first_cmd_s = board_s();
        if (fault_from_first_cmd && !fault.t0_set) {
            fault.t0_set = true;
            fault.t0_s = first_cmd_s;
        }
    }
}

static void drain_serial(void)
{
    uint8_t buf[512];
    for (;;) {
        ssize_t n = read(ser_fd, buf, sizeof buf);
        if (n <= 0)
            return;
        bridge_serial_rx(&br, buf, (uint32_t)n, board_us());
        note_first_command();
    }
}

static void drain_can(void)
{
    uint8_t buf[1024];
    for (;;) {
        struct sockaddr_storage from;
        socklen_t fl = sizeof from;
        ssize_t n = recvfrom(can_rx, buf, sizeof buf, 0, (struct sockaddr *)&from, &fl);
        if (n <= 0)
            return;
        uint16_t src = ntohs(from.ss_family == AF_INET ? ((struct sockaddr_in *)&from)->sin_port
                                                        : ((struct sockaddr_in6 *)&from)->sin6_port);
        if (src == can_tx_port)
            continue;                 /* our own frame, looped back */
        struct mp_can_msg m;
        if (mp_can_unpack(buf, (size_t)n, &m) < 0) {
            br.frame_errors++;
            continue;
        }
        bridge_can_rx(&br, m.arbitration_id, m.is_extended_id, m.is_error_frame, m.data, m.len, board_us());
        note_first_command();
    }
}

static void flush_delayed(void)
{
    int64_t now = board_ns();
    unsigned k = 0;
    for (unsigned i = 0; i < n_delayed; i++) {
        if (delayed[i].due_ns <= now)
            raw_send(&delayed[i].f);
        else
            delayed[k++] = delayed[i];
    }
    n_delayed = k;
}

static void on_signal(int sig) { got_signal = sig; }

static void usage(void)
{
    die("usage: rtctl-bridge --analog SOCK (--serial LINK | --can GROUP --port N [--fd] | --socketcan IFACE [--fd]) "
        "[--watchdog-ms MS] [--realtime PRIO] [--no-stall-discount]");
}

int main(int argc, char **argv)
{
    const char *analog = NULL, *serial = NULL, *group = NULL, *iface = NULL;
    int port = 43113, rt = 0;
    bool fd = false;
    double wd_ms = 5.0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--analog") && v) { analog = v; i++; }
        else if (!strcmp(a, "--serial") && v) { serial = v; i++; }
        else if (!strcmp(a, "--can") && v) { group = v; i++; }
        else if (!strcmp(a, "--port") && v) { port = atoi(v); i++; }
        else if (!strcmp(a, "--socketcan") && v) { iface = v; i++; }
        else if (!strcmp(a, "--watchdog-ms") && v) { wd_ms = atof(v); i++; }
        else if (!strcmp(a, "--realtime") && v) { rt = atoi(v); i++; }
        else if (!strcmp(a, "--fd")) fd = true;
        else if (!strcmp(a, "--no-stall-discount")) stall_discount = false;
        else usage();
    }
    if (!analog || (serial != NULL) + (group != NULL) + (iface != NULL) != 1)
        usage();
    if (!(wd_ms > 0.0 && wd_ms < 6553.5))
        die("--watchdog-ms must be within (0, 6553.5), got %g", wd_ms);
    if (port < 1 || port > 65535)
        die("--port must be within 1..65535, got %d", port);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);

    an_fd = socket(AF_UNIX, SOCK_SEQPACKET, 0);
    struct sockaddr_un sa = {.sun_family = AF_UNIX};
    snprintf(sa.sun_path, sizeof sa.sun_path, "%s", analog);
    if (an_fd < 0 || connect(an_fd, (struct sockaddr *)&sa, sizeof sa) < 0)
        die("cannot reach the analog front end at %s: %s", analog, strerror(errno));
    uint8_t hello[8];
    struct pollfd hp = {an_fd, POLLIN, 0};
    if (poll(&hp, 1, 10000) <= 0 || recv(an_fd, hello, sizeof hello, 0) < 4 || hello[0] != AN_HELLO)
        die("the analog front end at %s sent no hello", analog);
    struct bridge_params p = {
        .transport = serial ? BRIDGE_SERIAL : (fd ? BRIDGE_CAN_FD : BRIDGE_CAN),
        .watchdog_us = (uint32_t)(wd_ms * 1000.0 + 0.5),
        .length_bits = hello[1], .pressure_bits = hello[2], .dac_bits = hello[3],
    };
    if (p.length_bits < 2 || p.length_bits > BP_ADC_BITS || p.pressure_bits < 2 || p.pressure_bits > BP_ADC_BITS ||
        p.dac_bits < 2 || p.dac_bits > BP_DAC_BITS)
        die("the analog front end's converter widths %u/%u/%u are outside the protocol's", hello[1], hello[2], hello[3]);
    if (serial)
        open_serial(serial);
    else if (iface)
        open_socketcan(iface);
    else
        open_can(group, port);
    if (rt > 0) {   /* as Klipper's linux target with -r: a bridge has its CPU to itself */
        struct sched_param sp = {.sched_priority = rt};
        if (sched_setscheduler(0, SCHED_FIFO, &sp) < 0)
            fprintf(stderr, "rtctl-bridge: SCHED_FIFO %d not permitted: %s\n", rt, strerror(errno));
        if (mlockall(MCL_CURRENT | MCL_FUTURE) < 0)
            fprintf(stderr, "rtctl-bridge: mlockall: %s\n", strerror(errno));
    }
    t_start_ns = board_ns();
    bridge_init(&br, &p, board_us());
    uint8_t ready = AN_READY;
    an_send(&ready, 1);

    while (!stop_now && !got_signal) {
        uint32_t wait_us = bridge_next_deadline_us(&br, board_us());
        if (wait_us > 10000)
            wait_us = 10000;
        int64_t now = board_ns();
        for (unsigned i = 0; i < n_delayed; i++) {
            int64_t w = (delayed[i].due_ns - now) / 1000;
            if (w < (int64_t)wait_us)
                wait_us = w < 0 ? 0 : (uint32_t)w;
        }
        struct pollfd pf[2] = {{serial ? ser_fd : can_rx, POLLIN, 0}, {an_fd, POLLIN, 0}};
        struct timespec ts = {wait_us / 1000000, (long)(wait_us % 1000000) * 1000};
        int64_t t0 = mono_ns();
        ppoll(pf, 2, &ts, NULL);
        int64_t over = mono_ns() - t0 - (int64_t)wait_us * 1000;
        if (over > max_stall_ns)
            max_stall_ns = over;
        if (over > STALL_DISCOUNT_NS) {   /* this process was not scheduled: see the top of this file */
            stalls++;
            stalled_ns += over;
            uint8_t w[17] = {AN_STALL};
            double start = (double)(t0 + (int64_t)wait_us * 1000) * 1e-9, len = (double)over * 1e-9;
            memcpy(w + 1, &start, 8);
            memcpy(w + 9, &len, 8);
            an_send(w, sizeof w);
            if (stall_discount) {
                clock_skip_ns += over;
                for (unsigned i = 0; i < n_delayed; i++)
                    delayed[i].due_ns -= over;
            }
        }
        if (serial)
            drain_serial();
        else if (socketcan)
            drain_socketcan();
        else
            drain_can();
        an_drain();
        bridge_tick(&br, board_us());
        flush_delayed();
        if (query_pending) {
            query_pending = false;
            send_state();
        }
        if (fault.mode == F_CRASH && fault_active(&fault, board_s())) {
            event_text("crash (injected): the bridge stops");
            _exit(70);
        }
    }
    bridge_shutdown(&br, SHUTDOWN_BOARD);   /* stopping: outputs off before the process goes */
    if (link_path[0])
        unlink(link_path);
    return 0;
}
