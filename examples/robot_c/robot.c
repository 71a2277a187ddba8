/* A robot side of the wmr-cosim hardware-in-the-loop protocol, version 2 (docs/hil.md), in C99.
 *
 *   gcc -std=c99 -O2 -Wall -Werror -o robot robot.c -lm
 *   ./robot --port 47600 --lockstep          # a simulator stepping once per COMMAND
 *   ./robot --port 47600                     # real time: its own clock, period 1 ms
 *   wmr-cosim check-hardware --port 47600    # every rule of the protocol, a pass/fail table
 *
 * One UDP socket, one session at a time (HELLO/WELCOME, bound to the host's address, port and
 * session id), seq/ack in serial-number order, the limits (refused, never applied), STOP, the
 * session timeout, in real time the watchdog and the stream, and an optional shared key
 * (HMAC-SHA256, first 16 bytes, --key-file). Port 0 picks a free port; the first line printed
 * names the one bound.
 *
 * THE PLANT IS A PLACEHOLDER: the reduced WMR dynamics of wmr_cosim/components/plant.py (no
 * friction, no noise) with explicit Euler, the parameters of systems/iafc_circle.toml's robot.
 * For a real robot replace plant_reset(), plant_step() and plant_outputs(): apply the torques
 * to the motors, read the encoders and sensors. A physical robot ignores RESET (set SIMULATOR 0).
 */
#define _POSIX_C_SOURCE 200809L
#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define SIMULATOR 1              /* a RESET in HELLO restarts the plant (a physical robot: 0) */
enum { COMMAND = 1, MEASUREMENT, QUERY, STOP, HELLO, WELCOME };
enum { F_LOCKSTEP = 1, F_RESET = 2, F_AUTH = 4 };
enum { OK = 0, R_MODE = 1, R_STEP = 2, R_BUSY = 3, R_AUTH_REQUIRED = 4, R_AUTH_UNSUPPORTED = 5,
       R_TORQUE = 16, R_H = 17, R_TIME_JUMP = 18, R_TIME_BACKWARDS = 19 };
#define HEADER 32
#define TAG 16
#define MAX_CATCH_UP 10000
#define RECENT 64
static const int NVALUES[7] = {0, 5, 16, 0, 0, 1, 6};   /* doubles after the header, per kind */

/* ---- configuration ------------------------------------------------------------------------ */
static struct {
    int lockstep;
    double period, tau_max, max_step, max_time_jump, watchdog, session_timeout;
    unsigned char key[256];
    size_t key_len;              /* 0: no key */
} cfg = {0, 1e-3, 200.0, 0.1, 1.0, 0.1, 2.0, {0}, 0};

/* ---- SHA-256 and HMAC (FIPS 180-4, RFC 2104) ---------------------------------------------- */
typedef struct { uint32_t h[8]; unsigned char buf[64]; uint64_t len; size_t n; } sha256;
static const uint32_t K256[64] = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};
#define ROR(x, n) (((x) >> (n)) | ((x) << (32 - (n))))

static void sha_block(sha256 *s, const unsigned char *p) {
    uint32_t w[64], a, b, c, d, e, f, g, h, t1, t2;
    int i;
    for (i = 0; i < 16; i++)
        w[i] = (uint32_t)p[4 * i] << 24 | (uint32_t)p[4 * i + 1] << 16 | (uint32_t)p[4 * i + 2] << 8 | p[4 * i + 3];
    for (i = 16; i < 64; i++)
        w[i] = (ROR(w[i - 2], 17) ^ ROR(w[i - 2], 19) ^ (w[i - 2] >> 10)) + w[i - 7]
             + (ROR(w[i - 15], 7) ^ ROR(w[i - 15], 18) ^ (w[i - 15] >> 3)) + w[i - 16];
    a = s->h[0]; b = s->h[1]; c = s->h[2]; d = s->h[3]; e = s->h[4]; f = s->h[5]; g = s->h[6]; h = s->h[7];
    for (i = 0; i < 64; i++) {
        t1 = h + (ROR(e, 6) ^ ROR(e, 11) ^ ROR(e, 25)) + ((e & f) ^ (~e & g)) + K256[i] + w[i];
        t2 = (ROR(a, 2) ^ ROR(a, 13) ^ ROR(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
        h = g; g = f; f = e; e = d + t1; d = c; c = b; b = a; a = t1 + t2;
    }
    s->h[0] += a; s->h[1] += b; s->h[2] += c; s->h[3] += d; s->h[4] += e; s->h[5] += f; s->h[6] += g; s->h[7] += h;
}

static void sha_init(sha256 *s) {
    static const uint32_t h0[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                                   0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    memcpy(s->h, h0, sizeof h0);
    s->len = 0;
    s->n = 0;
}

static void sha_update(sha256 *s, const unsigned char *p, size_t n) {
    s->len += n;
    while (n--) {
        s->buf[s->n++] = *p++;
        if (s->n == 64) { sha_block(s, s->buf); s->n = 0; }
    }
}

static void sha_final(sha256 *s, unsigned char out[32]) {
    uint64_t bits = s->len * 8;
    unsigned char pad = 0x80, zero = 0, lenb[8];
    int i;
    sha_update(s, &pad, 1);
    while (s->n != 56) sha_update(s, &zero, 1);
    for (i = 0; i < 8; i++) lenb[i] = (unsigned char)(bits >> (56 - 8 * i));
    sha_update(s, lenb, 8);
    for (i = 0; i < 32; i++) out[i] = (unsigned char)(s->h[i / 4] >> (24 - 8 * (i % 4)));
}

/* The first 16 bytes of HMAC-SHA256(cfg.key, data). */
static void hmac_tag(const unsigned char *data, size_t n, unsigned char out[TAG]) {
    unsigned char k[64] = {0}, pad[64], inner[32], full[32];
    sha256 s;
    int i;
    if (cfg.key_len > 64) { sha_init(&s); sha_update(&s, cfg.key, cfg.key_len); sha_final(&s, k); }
    else memcpy(k, cfg.key, cfg.key_len);
    for (i = 0; i < 64; i++) pad[i] = k[i] ^ 0x36;
    sha_init(&s); sha_update(&s, pad, 64); sha_update(&s, data, n); sha_final(&s, inner);
    for (i = 0; i < 64; i++) pad[i] = k[i] ^ 0x5c;
    sha_init(&s); sha_update(&s, pad, 64); sha_update(&s, inner, 32); sha_final(&s, full);
    memcpy(out, full, TAG);
}

/* ---- the wire: little-endian, whatever the controller's byte order ------------------------ */
typedef struct {
    int kind, flags;
    uint32_t session, seq, ack, code;
    double time, v[16];
} msg;

static uint32_t get_u32(const unsigned char *p) {
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}
static void put_u32(unsigned char *p, uint32_t x) {
    p[0] = (unsigned char)x; p[1] = (unsigned char)(x >> 8); p[2] = (unsigned char)(x >> 16); p[3] = (unsigned char)(x >> 24);
}
static double get_f64(const unsigned char *p) {
    uint64_t u = (uint64_t)get_u32(p) | (uint64_t)get_u32(p + 4) << 32;
    double d;
    memcpy(&d, &u, 8);
    return d;
}
static void put_f64(unsigned char *p, double d) {
    uint64_t u;
    memcpy(&u, &d, 8);
    put_u32(p, (uint32_t)u);
    put_u32(p + 4, (uint32_t)(u >> 32));
}

/* A datagram of kind k with nv values; tagged when the robot has a key (and tagged != 0). */
static size_t pack(unsigned char *out, int kind, int flags, uint32_t session, uint32_t seq, uint32_t ack,
                   uint32_t code, double t, const double *v, int nv, int tagged) {
    int i;
    size_t n = HEADER + 8 * (size_t)nv;
    if (tagged && cfg.key_len) flags |= F_AUTH;
    memcpy(out, "WMRH", 4);
    out[4] = 2;
    out[5] = (unsigned char)kind;
    out[6] = (unsigned char)flags;
    out[7] = (unsigned char)(flags >> 8);
    put_u32(out + 8, session); put_u32(out + 12, seq); put_u32(out + 16, ack); put_u32(out + 20, code);
    put_f64(out + 24, t);
    for (i = 0; i < nv; i++) put_f64(out + HEADER + 8 * i, v[i]);
    if (flags & F_AUTH) { hmac_tag(out, n, out + n); n += TAG; }
    return n;
}

/* Parse: 0 valid; -1 malformed; -2 another version; -3 a missing, unexpected or wrong tag. */
static int unpack(const unsigned char *p, size_t n, msg *m) {
    size_t size;
    int i, nv;
    unsigned char tag[TAG];
    if (n < 6 || memcmp(p, "WMRH", 4) != 0) return -1;
    if (p[4] != 2) return -2;
    if (n < HEADER || p[5] < COMMAND || p[5] > WELCOME) return -1;
    m->kind = p[5];
    m->flags = p[6] | p[7] << 8;
    if (m->flags & ~(F_LOCKSTEP | F_RESET | F_AUTH)) return -1;
    nv = NVALUES[m->kind];
    size = HEADER + 8 * (size_t)nv + ((m->flags & F_AUTH) ? TAG : 0);
    if (n != size) return -1;
    if ((m->flags & F_AUTH) != 0) {
        if (!cfg.key_len) return -3;
        hmac_tag(p, n - TAG, tag);
        {   /* constant time */
            unsigned char diff = 0;
            for (i = 0; i < TAG; i++) diff |= (unsigned char)(tag[i] ^ p[n - TAG + i]);
            if (diff) return -3;
        }
    } else if (cfg.key_len) {
        return -3;
    }
    m->session = get_u32(p + 8); m->seq = get_u32(p + 12); m->ack = get_u32(p + 16); m->code = get_u32(p + 20);
    m->time = get_f64(p + 24);
    if (!isfinite(m->time)) return -1;
    for (i = 0; i < nv; i++) {
        m->v[i] = get_f64(p + HEADER + 8 * i);
        if (!isfinite(m->v[i])) return -1;
    }
    return 0;
}

static int seq_newer(uint32_t a, uint32_t b) {   /* serial-number order (RFC 1982) */
    uint32_t d = a - b;
    return d != 0 && d < 0x80000000u;
}
static uint32_t seq_next(uint32_t a) { return a + 1 ? a + 1 : 1; }

/* ---- the placeholder plant (replace for a real robot) ------------------------------------- */
static const double R_ = 0.15, B_ = 0.75, D_ = 0.03, M_ = 31.0, MC_ = 30.0, IC_ = 15.625, IW_ = 0.005, IM_ = 0.0025;
static struct {
    double t, x, y, phi, thr, thl, wr, wl;   /* time, pose of P_c, wheel angles and speeds */
    double tau[4];                            /* the torques held over the last step */
    double mi[4];                             /* M_bar^-1 */
} plant;

static void plant_accel(const double tau[4], double *ar, double *al) {
    double c = R_ / (2 * B_), kv = R_ * R_ / (2 * B_) * D_ * MC_ * c * (plant.wr - plant.wl);
    double gr = tau[0] - tau[2] - kv * plant.wl, gl = tau[1] - tau[3] + kv * plant.wr;
    *ar = plant.mi[0] * gr + plant.mi[1] * gl;
    *al = plant.mi[2] * gr + plant.mi[3] * gl;
}

static void plant_reset(double t0) {
    double c = R_ / (2 * B_), mw = 0.5 * (M_ - MC_), I = IC_ + MC_ * D_ * D_ + 2 * mw * B_ * B_ + 2 * IM_;
    double a = c * c * (M_ * B_ * B_ + I) + IW_, o = c * c * (M_ * B_ * B_ - I), det = a * a - o * o;
    memset(&plant, 0, sizeof plant);
    plant.mi[0] = a / det; plant.mi[1] = -o / det; plant.mi[2] = -o / det; plant.mi[3] = a / det;
    plant.t = t0;
    plant.x = 1.0;                                   /* systems/iafc_circle.toml: on the circle */
    plant.phi = 2 * atan(1.0) - asin(D_ / 1.0);      /* pi/2 - asin(d / R), R = 1 m */
}

/* Explicit Euler over [t, t + h] with the torques held (the motor torque is tau - tau_d). */
static void plant_step(double t, double h, const double tau[4]) {
    double c = R_ / (2 * B_), ar, al, v, om;
    plant_accel(tau, &ar, &al);
    v = 0.5 * R_ * (plant.wr + plant.wl);
    om = c * (plant.wr - plant.wl);
    plant.x += h * (v * cos(plant.phi) - D_ * om * sin(plant.phi));
    plant.y += h * (v * sin(plant.phi) + D_ * om * cos(plant.phi));
    plant.phi += h * om;
    plant.thr += h * plant.wr;
    plant.thl += h * plant.wl;
    plant.wr += h * ar;
    plant.wl += h * al;
    memcpy(plant.tau, tau, sizeof plant.tau);
    plant.t = t + h;
}

static void plant_outputs(double y[16]) {
    double c = R_ / (2 * B_), v = 0.5 * R_ * (plant.wr + plant.wl), om = c * (plant.wr - plant.wl), ar, al;
    plant_accel(plant.tau, &ar, &al);
    y[0] = plant.x; y[1] = plant.y; y[2] = plant.phi;
    y[3] = v * cos(plant.phi) - D_ * om * sin(plant.phi);
    y[4] = v * sin(plant.phi) + D_ * om * cos(plant.phi);
    y[5] = om; y[6] = v; y[7] = om;
    y[8] = plant.thr; y[9] = plant.thl; y[10] = plant.wr; y[11] = plant.wl;
    y[12] = ar; y[13] = al;
    y[14] = plant.tau[0]; y[15] = plant.tau[1];      /* tau_meas: the motor torques as commanded */
}

/* ---- the robot side: states and rules (docs/hil.md, "Messages and what they do") ---------- */
static struct {
    int fd, in_session;
    struct sockaddr_in peer;
    uint32_t session, last_cmd, code, meas_seq;
    double h, torques[4], last_heard, last_cmd_at;
    unsigned char reply[256];
    size_t reply_len;                          /* lockstep: the cached reply (0: none) */
    uint32_t ended[RECENT];
    int n_ended;
    unsigned long received, dropped, refused, sessions;
} rb;

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int same_addr(const struct sockaddr_in *a, const struct sockaddr_in *b) {
    return a->sin_addr.s_addr == b->sin_addr.s_addr && a->sin_port == b->sin_port;
}

static void send_to(const unsigned char *p, size_t n, const struct sockaddr_in *to) {
    (void)sendto(rb.fd, p, n, 0, (const struct sockaddr *)to, sizeof *to);
}

static void send_welcome(uint32_t session, uint32_t code, const struct sockaddr_in *to, int tagged) {
    unsigned char out[128];
    double v[6] = {cfg.lockstep ? 0.0 : cfg.period, cfg.tau_max, cfg.max_step, cfg.max_time_jump,
                   cfg.watchdog, cfg.session_timeout};
    size_t n = pack(out, WELCOME, cfg.lockstep ? F_LOCKSTEP : 0, session, 0, 0, code, plant.t, v, 6, tagged);
    send_to(out, n, to);
}

static size_t make_measurement(unsigned char *out) {
    double y[16];
    plant_outputs(y);
    rb.meas_seq = seq_next(rb.meas_seq);
    return pack(out, MEASUREMENT, 0, rb.session, rb.meas_seq, rb.last_cmd, rb.code, plant.t, y, 16, 1);
}

static void send_measurement(void) {
    unsigned char out[256];
    size_t n = make_measurement(out);
    send_to(out, n, &rb.peer);
}

static void end_session(void) {
    rb.ended[rb.n_ended++ % RECENT] = rb.session;
    rb.in_session = 0;
    rb.session = 0;
    memset(rb.torques, 0, sizeof rb.torques);
    rb.reply_len = 0;
}

static int recently_ended(uint32_t id) {
    int i, n = rb.n_ended < RECENT ? rb.n_ended : RECENT;
    for (i = 0; i < n; i++)
        if (rb.ended[i] == id) return 1;
    return 0;
}

static int step_ok(double h) {
    if (cfg.lockstep) return h > 0.0 && h <= cfg.max_step;
    return fabs(h - cfg.period) <= 1e-6 * cfg.period;
}

static void on_hello(const msg *m, const struct sockaddr_in *from, double now) {
    uint32_t code = OK;
    if (m->session == 0 || recently_ended(m->session)) { rb.dropped++; return; }   /* a replay */
    if (rb.in_session && !same_addr(from, &rb.peer)) { send_welcome(m->session, R_BUSY, from, 1); return; }
    if (!!(m->flags & F_LOCKSTEP) != cfg.lockstep) code = R_MODE;
    else if (m->v[0] != 0.0 && !step_ok(m->v[0])) code = R_STEP;
    if (code != OK) { rb.refused++; send_welcome(m->session, code, from, 1); return; }
    if (rb.in_session) end_session();          /* the same peer opens a new session: it restarted */
    if ((m->flags & F_RESET) && SIMULATOR) plant_reset(m->time);
    rb.in_session = 1;
    rb.peer = *from;
    rb.session = m->session;
    rb.h = m->v[0];
    rb.last_cmd = rb.code = rb.meas_seq = 0;
    rb.reply_len = 0;
    memset(rb.torques, 0, sizeof rb.torques);
    rb.last_heard = rb.last_cmd_at = now;
    rb.sessions++;
    send_welcome(m->session, OK, from, 1);
}

static uint32_t command_refusal(const msg *m) {
    double h = m->v[0], ahead;
    int i;
    if (!(h > 0.0 && h <= cfg.max_step)) return R_H;
    if (!cfg.lockstep && rb.h == 0.0 && !step_ok(h)) return R_STEP;
    for (i = 1; i < 5; i++)
        if (fabs(m->v[i]) > cfg.tau_max) return R_TORQUE;
    if (cfg.lockstep) {
        ahead = m->time - plant.t;
        if (ahead < -0.5 * h) return R_TIME_BACKWARDS;
        if (ahead > cfg.max_time_jump || ahead > MAX_CATCH_UP * h) return R_TIME_JUMP;
    }
    return OK;
}

static void on_command(const msg *m, double now) {
    double held[4];
    int i;
    if (m->seq != 0 && m->seq == rb.last_cmd) {            /* a resend: the cached reply, no step */
        if (cfg.lockstep && rb.reply_len) send_to(rb.reply, rb.reply_len, &rb.peer);
        return;
    }
    if (m->seq == 0 || (rb.last_cmd && !seq_newer(m->seq, rb.last_cmd))) { rb.dropped++; return; }
    rb.last_cmd = m->seq;
    rb.code = command_refusal(m);
    if (rb.code != OK) {                                   /* refused: zero torque, not stepped */
        rb.refused++;
        memset(rb.torques, 0, sizeof rb.torques);
        if (cfg.lockstep) { rb.reply_len = make_measurement(rb.reply); send_to(rb.reply, rb.reply_len, &rb.peer); }
        return;
    }
    memcpy(rb.torques, m->v + 1, sizeof rb.torques);
    rb.last_cmd_at = now;
    if (!cfg.lockstep) {
        if (rb.h == 0.0) rb.h = m->v[0];
        return;
    }
    memcpy(held, plant.tau, sizeof held);                  /* catch up (commands were lost) */
    for (i = 0; i <= MAX_CATCH_UP && m->time - plant.t > 0.5 * m->v[0]; i++) plant_step(plant.t, m->v[0], held);
    plant_step(m->time, m->v[0], rb.torques);
    rb.reply_len = make_measurement(rb.reply);
    send_to(rb.reply, rb.reply_len, &rb.peer);
}

static void on_datagram(const unsigned char *p, size_t n, const struct sockaddr_in *from, double now) {
    msg m;
    int r = unpack(p, n, &m);
    rb.received++;
    if (r == -3 && !rb.in_session && n >= HEADER && p[5] == HELLO) {   /* an AUTH mismatch: say so */
        rb.refused++;
        send_welcome(get_u32(p + 8), (p[6] & F_AUTH) ? R_AUTH_UNSUPPORTED : R_AUTH_REQUIRED, from, 0);
        return;
    }
    if (r != 0) { rb.dropped++; return; }
    if (rb.in_session && m.session == rb.session && same_addr(from, &rb.peer)) {
        rb.last_heard = now;
        switch (m.kind) {
        case COMMAND: on_command(&m, now); return;
        case QUERY: send_measurement(); return;     /* not stepped; the cached reply stays */
        case STOP:
            if (rb.last_cmd && !seq_newer(m.seq, rb.last_cmd)) { rb.dropped++; return; }   /* a replay */
            end_session();
            return;
        case HELLO: send_welcome(rb.session, OK, &rb.peer, 1); return;   /* its WELCOME was lost */
        default: rb.dropped++; return;
        }
    }
    if (m.kind == HELLO) { on_hello(&m, from, now); return; }
    rb.dropped++;                                   /* a stranger: no session, foreign, other session */
}

/* Real time: one period with the held torques (zero after the watchdog), then a MEASUREMENT. */
static void tick(double now) {
    int i, any = 0;
    for (i = 0; i < 4; i++) any |= rb.torques[i] != 0.0;
    if (any && now - rb.last_cmd_at > cfg.watchdog) memset(rb.torques, 0, sizeof rb.torques);
    plant_step(plant.t, cfg.period, rb.torques);
    send_measurement();
}

/* ---- main: options, the socket, the loop -------------------------------------------------- */
static volatile sig_atomic_t stop_flag = 0;
static void on_signal(int sig) { (void)sig; stop_flag = 1; }

static int read_key(const char *path) {
    FILE *f = fopen(path, "rb");
    size_t n, a = 0;
    unsigned char buf[sizeof cfg.key + 1];
    if (!f) { fprintf(stderr, "robot: cannot read the key file %s (%s)\n", path, strerror(errno)); return -1; }
    n = fread(buf, 1, sizeof buf, f);
    fclose(f);
    while (n > 0 && (buf[n - 1] == ' ' || (buf[n - 1] >= 9 && buf[n - 1] <= 13))) n--;
    while (a < n && (buf[a] == ' ' || (buf[a] >= 9 && buf[a] <= 13))) a++;
    if (n - a < 16 || n - a > sizeof cfg.key) {
        fprintf(stderr, "robot: the key in %s must have 16-%zu bytes\n", path, sizeof cfg.key);
        return -1;
    }
    cfg.key_len = n - a;
    memcpy(cfg.key, buf + a, cfg.key_len);
    return 0;
}

static int parse_args(int argc, char **argv, const char **host, int *port, double *duration) {
    int i;
    for (i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--lockstep")) { cfg.lockstep = 1; continue; }
        if (!v) break;
        i++;
        if (!strcmp(a, "--port")) *port = atoi(v);
        else if (!strcmp(a, "--host")) *host = v;
        else if (!strcmp(a, "--period")) cfg.period = atof(v);
        else if (!strcmp(a, "--tau-max")) cfg.tau_max = atof(v);
        else if (!strcmp(a, "--max-step")) cfg.max_step = atof(v);
        else if (!strcmp(a, "--max-time-jump")) cfg.max_time_jump = atof(v);
        else if (!strcmp(a, "--watchdog")) cfg.watchdog = atof(v);
        else if (!strcmp(a, "--session-timeout")) cfg.session_timeout = atof(v);
        else if (!strcmp(a, "--duration")) *duration = atof(v);
        else if (!strcmp(a, "--key-file")) { if (read_key(v)) return -1; }
        else { i--; break; }
    }
    if (i < argc || *port < 0 || *port > 65535 || !(cfg.period > 0) || !(cfg.tau_max > 0) || !(cfg.max_step > 0)
        || !(cfg.max_time_jump > 0) || !(cfg.watchdog > 0) || !(cfg.session_timeout > 0)) {
        fprintf(stderr, "usage: robot --port P [--host A] [--lockstep] [--period S] [--tau-max X] [--max-step S]\n"
                        "             [--max-time-jump S] [--watchdog S] [--session-timeout S] [--key-file F]\n"
                        "             [--duration S]   (port 0: any free port; limits > 0)\n");
        return -1;
    }
    return 0;
}

static int open_socket(const char *host, int port) {
    struct sockaddr_in a;
    socklen_t len = sizeof a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons((uint16_t)port);
    if (inet_pton(AF_INET, host, &a.sin_addr) != 1) { fprintf(stderr, "robot: --host %s: not an IPv4 address\n", host); return -1; }
    if ((ntohl(a.sin_addr.s_addr) >> 24) != 127 && !cfg.key_len)
        fprintf(stderr, "robot: warning: %s is beyond loopback and there is no key (--key-file)\n", host);
    rb.fd = socket(AF_INET, SOCK_DGRAM, 0);
    if (rb.fd < 0 || bind(rb.fd, (struct sockaddr *)&a, sizeof a) != 0) {
        fprintf(stderr, "robot: cannot bind udp://%s:%d (%s)\n", host, port, strerror(errno));
        return -1;
    }
    getsockname(rb.fd, (struct sockaddr *)&a, &len);
    printf("robot: listening on udp://%s:%d (%s, period %g s; tau_max %g N m, max_step %g s, max_time_jump %g s, "
           "watchdog %g s, session_timeout %g s, %s; protocol v2; placeholder plant)\n", host, ntohs(a.sin_port),
           cfg.lockstep ? "lockstep" : "real time", cfg.lockstep ? 0.0 : cfg.period, cfg.tau_max, cfg.max_step,
           cfg.max_time_jump, cfg.watchdog, cfg.session_timeout, cfg.key_len ? "key" : "no key");
    fflush(stdout);
    return 0;
}

int main(int argc, char **argv) {
    const char *host = "127.0.0.1";
    int port = -1;
    double duration = 0.0, start, next_tick = 0.0;
    struct sigaction sa;
    if (parse_args(argc, argv, &host, &port, &duration) || port < 0 || open_socket(host, port)) return 2;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    plant_reset(0.0);
    start = now_s();
    while (!stop_flag) {
        double now = now_s(), wait = 0.05;
        fd_set fds;
        struct timeval tv;
        if (duration > 0.0 && now - start >= duration) break;
        if (rb.in_session && now - rb.last_heard > cfg.session_timeout) end_session();
        if (rb.in_session && !cfg.lockstep) {
            if (next_tick == 0.0) next_tick = now + cfg.period;
            if (now >= next_tick) {
                tick(now);
                next_tick += cfg.period;
                if (now - next_tick > 0.1) next_tick = now + cfg.period;   /* fell far behind */
                continue;
            }
            wait = next_tick - now;
        } else {
            next_tick = 0.0;
        }
        FD_ZERO(&fds);
        FD_SET(rb.fd, &fds);
        tv.tv_sec = (time_t)wait;
        tv.tv_usec = (suseconds_t)((wait - (double)tv.tv_sec) * 1e6);
        if (select(rb.fd + 1, &fds, NULL, NULL, &tv) > 0) {
            unsigned char buf[2048];
            struct sockaddr_in from;
            socklen_t flen = sizeof from;
            ssize_t n = recvfrom(rb.fd, buf, sizeof buf, 0, (struct sockaddr *)&from, &flen);
            if (n >= 0) on_datagram(buf, (size_t)n, &from, now_s());
        }
    }
    printf("robot: stopped: received %lu, dropped %lu, refused %lu, sessions %lu\n", rb.received, rb.dropped,
           rb.refused, rb.sessions);
    close(rb.fd);
    return 0;
}
