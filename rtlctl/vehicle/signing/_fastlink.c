/* The signing relay's data path once the vehicles are chosen, outside Python.
 *
 * Why: every frame that crosses from MAVSDK's C++ into Python and back costs a thread wake-up,
 * the GIL and two ctypes calls (about 60 us each way on a loopback link, docs/signing.md), so a
 * relay in Python makes a signed parameter round trip 1.5x an unsigned one. Two ways here, no
 * frame entering Python in either:
 *   - inline (a udpin:// link): MAVSDK opens the port itself and its own recvfrom and sendto
 *     verify and sign (the "inline" section below): no thread between the link and MAVSDK;
 *   - on a reading thread of its own (udpout://, `rtlctl return`, or where MAVSDK's calls
 *     cannot be redirected): the thread verifies what the link brings and hands it to MAVSDK
 *     (mavsdk_pass_received_raw_bytes), and MAVSDK's raw-bytes callback signs and sends on
 *     MAVSDK's own thread.
 *
 * The rules are rtlctl/base/mavsign.py's (Verifier.filter, sign_frame, strip_signature), the
 * reference this file is cross-checked against frame by frame in tests/test_signing_native.py;
 * the timestamp rule is rtlctl/vehicle/signing/clock.py's (relay.py persists what this side used).
 * Nothing here decides what to sign or whom to trust: relay.py hands over a key, a clock, the
 * streams already heard and the peers, and takes the counts back.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <pthread.h>
#include <stdint.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

/* inline (below): Linux's loader on x86-64 and arm64; elsewhere the reading thread carries the
 * link */
#if defined(__linux__) && (defined(__x86_64__) || defined(__aarch64__))
#define INLINE_SUPPORTED 1
#include <link.h>
#include <sys/mman.h>
#include <sys/uio.h>
#endif

#define STX_V2 0xFD
#define STX_V1 0xFE
#define IFLAG_SIGNED 0x01
#define HEADER_V2 10
#define HEADER_V1 6
#define SIGNATURE_LEN 13
#define EPOCH_2015_S 1420070400LL
#define TICKS_PER_S 100000LL
#define NEW_STREAM_SLACK (60 * TICKS_PER_S)
#define MAX_PEERS 64 /* udpin: addresses heard speaking MAVLink (a fleet behind a router: a few) */
#define STREAM_SLOTS 4096 /* (system, component, link id) streams remembered */
#define MAX_DATAGRAM 65536

enum { V_ACCEPTED, V_RADIO, V_UNSIGNED, V_BAD_SIGNATURE, V_REPLAYED, N_VERDICTS };
static const char *VERDICT_NAMES[N_VERDICTS] = {"accepted", "radio", "unsigned", "bad_signature",
                                                "replayed"};

/* ---- SHA-256 (FIPS 180-4), for the 6-byte signature ------------------------------------- */
typedef struct {
    uint32_t h[8];
    uint8_t buf[64];
    uint64_t len;
    size_t fill;
} sha256_t;

static const uint32_t K256[64] = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
    0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
    0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
    0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
    0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
    0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
    0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
    0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
    0xc67178f2};

#define ROR(x, n) (((x) >> (n)) | ((x) << (32 - (n))))

static void sha256_block(sha256_t *s, const uint8_t *p) {
    uint32_t w[64], a, b, c, d, e, f, g, h;
    for (int i = 0; i < 16; i++)
        w[i] = (uint32_t)p[4 * i] << 24 | (uint32_t)p[4 * i + 1] << 16 |
               (uint32_t)p[4 * i + 2] << 8 | p[4 * i + 3];
    for (int i = 16; i < 64; i++) {
        uint32_t s0 = ROR(w[i - 15], 7) ^ ROR(w[i - 15], 18) ^ (w[i - 15] >> 3);
        uint32_t s1 = ROR(w[i - 2], 17) ^ ROR(w[i - 2], 19) ^ (w[i - 2] >> 10);
        w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    a = s->h[0], b = s->h[1], c = s->h[2], d = s->h[3];
    e = s->h[4], f = s->h[5], g = s->h[6], h = s->h[7];
    for (int i = 0; i < 64; i++) {
        uint32_t t1 = h + (ROR(e, 6) ^ ROR(e, 11) ^ ROR(e, 25)) + ((e & f) ^ (~e & g)) + K256[i] +
                      w[i];
        uint32_t t2 = (ROR(a, 2) ^ ROR(a, 13) ^ ROR(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
        h = g, g = f, f = e, e = d + t1, d = c, c = b, b = a, a = t1 + t2;
    }
    s->h[0] += a, s->h[1] += b, s->h[2] += c, s->h[3] += d;
    s->h[4] += e, s->h[5] += f, s->h[6] += g, s->h[7] += h;
}

static void sha256_init(sha256_t *s) {
    static const uint32_t H0[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                                   0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    memcpy(s->h, H0, sizeof H0);
    s->len = 0;
    s->fill = 0;
}

static void sha256_update(sha256_t *s, const uint8_t *p, size_t n) {
    s->len += n;
    while (n) {
        size_t take = 64 - s->fill < n ? 64 - s->fill : n;
        memcpy(s->buf + s->fill, p, take);
        s->fill += take, p += take, n -= take;
        if (s->fill == 64) {
            sha256_block(s, s->buf);
            s->fill = 0;
        }
    }
}

/* The first 6 bytes of SHA-256(key + part): all a MAVLink signature keeps. */
static void signature6(const uint8_t key[32], const uint8_t *part, size_t n, uint8_t out[6]) {
    sha256_t s;
    uint8_t pad[72] = {0x80};
    uint64_t bits;
    sha256_init(&s);
    sha256_update(&s, key, 32);
    sha256_update(&s, part, n);
    bits = s.len * 8;
    size_t padlen = (s.fill < 56 ? 56 : 120) - s.fill;
    for (int i = 0; i < 8; i++) pad[padlen + i] = (uint8_t)(bits >> (56 - 8 * i));
    sha256_update(&s, pad, padlen + 8);
    for (int i = 0; i < 6; i++) out[i] = (uint8_t)(s.h[i / 4] >> (24 - 8 * (i % 4)));
}

/* ---- frames ------------------------------------------------------------------------------ */
static uint16_t FLAG_CRC_DELTA[256]; /* mavsign._flag_crc_deltas: the CRC change of the flag */

static uint16_t crc_step(uint16_t crc, uint8_t byte) {
    uint8_t tmp = byte ^ (uint8_t)(crc & 0xFF);
    tmp ^= (uint8_t)(tmp << 4);
    return (uint16_t)((crc >> 8) ^ ((uint16_t)tmp << 8) ^ ((uint16_t)tmp << 3) ^ (tmp >> 4));
}

static void init_crc_deltas(void) {
    uint16_t crc = 0;
    uint8_t head[10] = {0, IFLAG_SIGNED};
    for (int i = 0; i < 10; i++) crc = crc_step(crc, head[i]);
    FLAG_CRC_DELTA[0] = crc;
    for (int n = 1; n < 256; n++) FLAG_CRC_DELTA[n] = crc = crc_step(crc, 0);
}

static int64_t now_ticks(void) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    int64_t t = ((int64_t)ts.tv_sec - EPOCH_2015_S) * TICKS_PER_S + ts.tv_nsec / 10000;
    return t < 0 ? 0 : t;
}

/* An unsigned v2 frame (`n` bytes) signed into `out` (n + 13 bytes). */
static size_t sign_into(const uint8_t *f, size_t n, const uint8_t key[32], uint8_t link_id,
                        int64_t stamp, uint8_t *out) {
    size_t crc_at = HEADER_V2 + f[1];
    memcpy(out, f, n);
    out[2] |= IFLAG_SIGNED;
    uint16_t crc = (uint16_t)((f[crc_at] | f[crc_at + 1] << 8) ^ FLAG_CRC_DELTA[f[1]]);
    out[crc_at] = (uint8_t)crc, out[crc_at + 1] = (uint8_t)(crc >> 8);
    out[n] = link_id;
    for (int i = 0; i < 6; i++) out[n + 1 + i] = (uint8_t)((uint64_t)stamp >> (8 * i));
    signature6(key, out, n + 7, out + n + 7);
    return n + SIGNATURE_LEN;
}

/* A signed frame's unsigned twin into `out`; its length. */
static size_t strip_into(const uint8_t *f, uint8_t *out) {
    size_t crc_at = HEADER_V2 + f[1];
    memcpy(out, f, crc_at + 2);
    out[2] &= (uint8_t)~IFLAG_SIGNED;
    uint16_t crc = (uint16_t)((f[crc_at] | f[crc_at + 1] << 8) ^ FLAG_CRC_DELTA[f[1]]);
    out[crc_at] = (uint8_t)crc, out[crc_at + 1] = (uint8_t)(crc >> 8);
    return crc_at + 2;
}

/* ---- the link ---------------------------------------------------------------------------- */
typedef void (*pass_fn_t)(void *, const uint8_t *, size_t);
typedef void (*raw_cb_t)(const uint8_t *, size_t, void *);
typedef void *(*subscribe_fn_t)(void *, raw_cb_t, void *);
typedef void (*unsubscribe_fn_t)(void *, void *);

typedef struct {
    PyObject_HEAD
    int fd;
    uint8_t key[32];
    uint8_t link_id;
    /* verifying (the reading thread; Python reads it under verify_lock) */
    pthread_mutex_t verify_lock;
    uint32_t stream_key[STREAM_SLOTS]; /* (sys << 16 | comp << 8 | link) + 1; 0: empty */
    int64_t stream_last[STREAM_SLOTS];
    int64_t vclock; /* the newest verified timestamp (Verifier.clock); the signer reads it */
    uint64_t counts[N_VERDICTS];
    uint8_t signed_ids[32], unsigned_ids[32]; /* bit sets of system ids */
    /* signing (MAVSDK's threads) */
    /* Signing and sending as one step, so frames leave in timestamp order (a vehicle drops
     * one older than the last of its stream); apart from verify_lock, so the reading thread
     * never waits for a send. */
    pthread_mutex_t send_lock; /* ticks, peers */
    int64_t ticks;
    struct sockaddr_in peers[MAX_PEERS];
    int n_peers;
    int learn_peers;
    /* MAVSDK */
    void *mavsdk;
    pass_fn_t pass;
    subscribe_fn_t subscribe;
    unsubscribe_fn_t unsubscribe;
    void *subscription;
    pthread_t thread;
    int running;
    volatile int stopping;
    /* inline: in MAVSDK's own socket calls (the section below) */
    int inline_port;   /* the UDP port of MAVSDK's socket; 0: not inline */
    int in_use;        /* calls inside the link right now (atomic) */
    uint64_t refused_calls; /* socket calls on the inline port that could bypass the rules */
} Link;

static int stream_find(Link *l, uint32_t key, int insert) {
    uint32_t k = key + 1, i = (key * 2654435761u) % STREAM_SLOTS;
    for (int probe = 0; probe < STREAM_SLOTS; probe++, i = (i + 1) % STREAM_SLOTS) {
        if (l->stream_key[i] == k) return (int)i;
        if (l->stream_key[i] == 0) {
            if (!insert) return -1;
            l->stream_key[i] = k;
            l->stream_last[i] = -1;
            return (int)i;
        }
    }
    return -2; /* full: a stream never heard cannot be trusted not to be a replay */
}

/* Verifier.filter: what of `data` passes, signatures taken off, into `out`; its length. */
static size_t verify_into(Link *l, const uint8_t *d, size_t n, uint8_t *out) {
    size_t i = 0, o = 0;
    while (i < n) {
        size_t end;
        uint32_t msg_id;
        uint8_t sysid;
        if (d[i] == STX_V2 && i + HEADER_V2 <= n) {
            end = i + HEADER_V2 + d[i + 1] + 2;
            if (d[i + 2] & IFLAG_SIGNED) {
                end += SIGNATURE_LEN;
                if (end > n) break;
                uint8_t sig[6];
                signature6(l->key, d + i, end - i - 6, sig);
                if (memcmp(sig, d + end - 6, 6) != 0) {
                    l->counts[V_BAD_SIGNATURE]++;
                } else {
                    int64_t stamp = 0;
                    for (int b = 5; b >= 0; b--) stamp = stamp << 8 | d[end - 12 + b];
                    uint32_t key = (uint32_t)d[i + 5] << 16 | (uint32_t)d[i + 6] << 8 | d[end - 13];
                    int slot = stream_find(l, key, 1);
                    int64_t last = slot >= 0 ? l->stream_last[slot] : -1;
                    int replayed = slot == -2 || (last >= 0 ? stamp <= last
                                                            : stamp + NEW_STREAM_SLACK < l->vclock);
                    if (replayed) {
                        l->counts[V_REPLAYED]++;
                    } else {
                        l->stream_last[slot] = stamp;
                        if (stamp > l->vclock)
                            __atomic_store_n(&l->vclock, stamp, __ATOMIC_RELAXED);
                        l->counts[V_ACCEPTED]++;
                        l->signed_ids[d[i + 5] >> 3] |= (uint8_t)(1 << (d[i + 5] & 7));
                        o += strip_into(d + i, out + o);
                    }
                }
                i = end;
                continue;
            }
            if (end > n) break;
            msg_id = d[i + 7] | (uint32_t)d[i + 8] << 8 | (uint32_t)d[i + 9] << 16;
            sysid = d[i + 5];
        } else if (d[i] == STX_V1 && i + HEADER_V1 <= n) {
            end = i + HEADER_V1 + d[i + 1] + 2;
            if (end > n) break;
            msg_id = d[i + 5];
            sysid = d[i + 3];
        } else {
            break;
        }
        if (msg_id == 109 || msg_id == 166) { /* mavsign.UNSIGNED_ALLOWED: radios inject them */
            l->counts[V_RADIO]++;
            memcpy(out + o, d + i, end - i);
            o += end - i;
        } else {
            l->counts[V_UNSIGNED]++;
            l->unsigned_ids[sysid >> 3] |= (uint8_t)(1 << (sysid & 7));
        }
        i = end;
    }
    return o;
}

/* relay._sign: every v2 frame of `data` signed (a signed one re-signed), v1 left out. */
static size_t sign_datagram(Link *l, const uint8_t *d, size_t n, uint8_t *out) {
    size_t i = 0, o = 0;
    while (i < n) {
        size_t end;
        if (d[i] == STX_V2 && i + HEADER_V2 <= n) {
            end = i + HEADER_V2 + d[i + 1] + 2 + (d[i + 2] & IFLAG_SIGNED ? SIGNATURE_LEN : 0);
        } else if (d[i] == STX_V1 && i + HEADER_V1 <= n) {
            end = i + HEADER_V1 + d[i + 1] + 2;
        } else {
            break;
        }
        if (end > n) break;
        if (d[i] == STX_V2) {
            uint8_t plain[300];
            const uint8_t *f = d + i;
            size_t len = end - i;
            if (f[2] & IFLAG_SIGNED) len = strip_into(f, plain), f = plain;
            /* SigningClock.heard then next(): never behind the vehicle, never repeated */
            int64_t vclock = __atomic_load_n(&l->vclock, __ATOMIC_RELAXED), now = now_ticks();
            int64_t floor_ticks = l->ticks > vclock ? l->ticks : vclock;
            l->ticks = now > floor_ticks + 1 ? now : floor_ticks + 1;
            o += sign_into(f, len, l->key, l->link_id, l->ticks, out + o);
        }
        i = end;
    }
    return o;
}

static void send_to_peers(Link *l, const uint8_t *d, size_t n) {
    for (int p = 0; p < l->n_peers; p++)
        sendto(l->fd, d, n, MSG_DONTWAIT, (struct sockaddr *)&l->peers[p], sizeof l->peers[p]);
}

/* Room for `n` bytes of frames once each is signed (the shortest frame is 12 bytes). */
static size_t signed_capacity(size_t n) { return n + SIGNATURE_LEN * (n / (HEADER_V2 + 2) + 1); }

/* MAVSDK's raw-bytes callback: on its own thread, never into Python. */
static void on_mavsdk_bytes(const uint8_t *d, size_t n, void *user) {
    Link *l = (Link *)user;
    uint8_t stack[2048];
    size_t cap = signed_capacity(n);
    uint8_t *out = cap <= sizeof stack ? stack : malloc(cap);
    if (out == NULL) return;
    pthread_mutex_lock(&l->send_lock);
    size_t o = sign_datagram(l, d, n, out);
    if (o) send_to_peers(l, out, o);
    pthread_mutex_unlock(&l->send_lock);
    if (out != stack) free(out);
}

/* The reading thread is the only one that adds peers: it looks without the lock. */
static void learn_peer(Link *l, const struct sockaddr_in *from) {
    for (int p = 0; p < l->n_peers; p++)
        if (l->peers[p].sin_addr.s_addr == from->sin_addr.s_addr &&
            l->peers[p].sin_port == from->sin_port)
            return;
    if (l->n_peers >= MAX_PEERS) return;
    pthread_mutex_lock(&l->send_lock);
    l->peers[l->n_peers] = *from;
    l->n_peers++;
    pthread_mutex_unlock(&l->send_lock);
}

static void *read_link(void *arg) {
    Link *l = (Link *)arg;
    uint8_t *in = malloc(MAX_DATAGRAM), *out = malloc(MAX_DATAGRAM);
    if (in == NULL || out == NULL) goto done;
    for (;;) {
        struct sockaddr_in from;
        socklen_t from_len = sizeof from;
        ssize_t n = recvfrom(l->fd, in, MAX_DATAGRAM, 0, (struct sockaddr *)&from, &from_len);
        if (l->stopping) break;
        if (n < 0) {
            if (errno == EINTR || errno == ECONNREFUSED || errno == EAGAIN) continue;
            break;
        }
        if (n == 0) continue;
        if (l->learn_peers && (in[0] == STX_V2 || in[0] == STX_V1)) learn_peer(l, &from);
        pthread_mutex_lock(&l->verify_lock);
        size_t o = verify_into(l, in, (size_t)n, out);
        pthread_mutex_unlock(&l->verify_lock);
        if (o) l->pass(l->mavsdk, out, o);
    }
done:
    free(in);
    free(out);
    return NULL;
}

/* ---- inline: inside MAVSDK's own socket calls --------------------------------------------
 *
 * Why: with the link read here and handed over (pass_received_raw_bytes), every frame from
 * the vehicle crosses one more thread than on a direct link — MAVSDK queues the bytes for its
 * own I/O thread — and on a loopback round trip that hop is what is left of signing's cost.
 * Inline, MAVSDK opens the UDP port itself (its udpin, as without a key) and its calls to
 * recvfrom and sendto go through verified_recv and signed_send: the same rules, on MAVSDK's
 * own I/O thread, no thread of ours. The calls are redirected in libcmavsdk's own
 * relocation table (its GOT) and nowhere else; every way it has to read or write a socket is
 * redirected, and on the inline port the ones that are not recvfrom, recv, read, sendto,
 * send or write refuse (they would pass frames unverified): fail closed. The redirection,
 * once made, stays (it passes straight through while no link is inline).
 */
#define MAX_INLINE 8
static pthread_mutex_t INLINE_LOCK = PTHREAD_MUTEX_INITIALIZER;
static Link *INLINE[MAX_INLINE];
static int N_INLINE; /* read without the lock first: 0 passes every call straight through */

#ifdef INLINE_SUPPORTED
static int REDIRECTED; /* 1: libcmavsdk's calls come here; -1: they could not be redirected */

/* The inline link whose port `fd` is bound to, held (in_use) until released. */
static Link *inline_link(int fd) {
    if (__atomic_load_n(&N_INLINE, __ATOMIC_ACQUIRE) == 0) return NULL;
    struct sockaddr_storage a;
    socklen_t n = sizeof a;
    if (getsockname(fd, (struct sockaddr *)&a, &n) != 0) return NULL; /* not a socket */
    int port;
    if (a.ss_family == AF_INET)
        port = ntohs(((struct sockaddr_in *)&a)->sin_port);
    else if (a.ss_family == AF_INET6)
        port = ntohs(((struct sockaddr_in6 *)&a)->sin6_port);
    else
        return NULL;
    Link *found = NULL;
    pthread_mutex_lock(&INLINE_LOCK);
    for (int i = 0; i < N_INLINE; i++)
        if (INLINE[i]->inline_port == port) {
            found = INLINE[i];
            __atomic_add_fetch(&found->in_use, 1, __ATOMIC_ACQ_REL);
            break;
        }
    pthread_mutex_unlock(&INLINE_LOCK);
    return found;
}

static void release(Link *l) { __atomic_sub_fetch(&l->in_use, 1, __ATOMIC_ACQ_REL); }

static __thread uint8_t *tl_in, *tl_out; /* per thread: MAVSDK reads on its I/O thread */

/* recvfrom on the inline socket: datagrams until one has a frame that passes, verified and
 * stripped (a datagram longer than `len` is cut, as the kernel would cut it). */
static ssize_t verified_recv(Link *l, int fd, void *buf, size_t len, int flags,
                             struct sockaddr *src, socklen_t *src_len) {
    if (flags & MSG_PEEK) {
        errno = EOPNOTSUPP;
        return -1;
    }
    if (tl_in == NULL) tl_in = malloc(MAX_DATAGRAM);
    if (tl_out == NULL) tl_out = malloc(MAX_DATAGRAM);
    if (tl_in == NULL || tl_out == NULL) {
        errno = ENOMEM;
        return -1;
    }
    socklen_t src_cap = src_len != NULL ? *src_len : 0;
    for (;;) {
        if (src_len != NULL) *src_len = src_cap;
        ssize_t n = recvfrom(fd, tl_in, MAX_DATAGRAM, flags & ~MSG_TRUNC, src, src_len);
        if (n <= 0) return n;
        pthread_mutex_lock(&l->verify_lock);
        size_t o = verify_into(l, tl_in, (size_t)n, tl_out);
        pthread_mutex_unlock(&l->verify_lock);
        if (o == 0) continue; /* nothing passed: the next one (EAGAIN on a non-blocking one) */
        size_t take = o < len ? o : len;
        memcpy(buf, tl_out, take);
        return (ssize_t)take;
    }
}

/* sendto on the inline socket: every frame signed, sent as one datagram. */
static ssize_t signed_send(Link *l, int fd, const void *buf, size_t len, int flags,
                           const struct sockaddr *to, socklen_t to_len) {
    uint8_t stack[2048];
    size_t cap = signed_capacity(len);
    uint8_t *out = cap <= sizeof stack ? stack : malloc(cap);
    if (out == NULL) {
        errno = ENOMEM;
        return -1;
    }
    pthread_mutex_lock(&l->send_lock);
    size_t o = sign_datagram(l, buf, len, out);
    ssize_t r = o ? sendto(fd, out, o, flags, to, to_len) : 0;
    pthread_mutex_unlock(&l->send_lock);
    if (out != stack) free(out);
    return r < 0 ? r : (ssize_t)len;
}

/* A call that could pass a frame around the verifier or the signer: one datagram waiting is
 * dropped (so that MAVSDK does not spin on a socket that stays readable), and the call fails. */
static ssize_t refused(Link *l, int fd, int receiving) {
    if (receiving) {
        uint8_t scrap[1];
        recvfrom(fd, scrap, sizeof scrap, MSG_DONTWAIT | MSG_TRUNC, NULL, NULL);
    }
    __atomic_add_fetch(&l->refused_calls, 1, __ATOMIC_RELAXED);
    release(l);
    errno = EOPNOTSUPP;
    return -1;
}

static ssize_t in_recvfrom(int fd, void *buf, size_t len, int flags, struct sockaddr *src,
                           socklen_t *src_len) {
    Link *l = inline_link(fd);
    if (l == NULL) return recvfrom(fd, buf, len, flags, src, src_len);
    ssize_t r = verified_recv(l, fd, buf, len, flags, src, src_len);
    release(l);
    return r;
}

static ssize_t in_recv(int fd, void *buf, size_t len, int flags) {
    return in_recvfrom(fd, buf, len, flags, NULL, NULL);
}

static ssize_t in_read(int fd, void *buf, size_t len) {
    Link *l = inline_link(fd);
    if (l == NULL) return read(fd, buf, len);
    ssize_t r = verified_recv(l, fd, buf, len, 0, NULL, NULL);
    release(l);
    return r;
}

static ssize_t in_sendto(int fd, const void *buf, size_t len, int flags,
                         const struct sockaddr *to, socklen_t to_len) {
    Link *l = inline_link(fd);
    if (l == NULL) return sendto(fd, buf, len, flags, to, to_len);
    ssize_t r = signed_send(l, fd, buf, len, flags, to, to_len);
    release(l);
    return r;
}

static ssize_t in_send(int fd, const void *buf, size_t len, int flags) {
    return in_sendto(fd, buf, len, flags, NULL, 0);
}

static ssize_t in_write(int fd, const void *buf, size_t len) {
    Link *l = inline_link(fd);
    if (l == NULL) return write(fd, buf, len);
    ssize_t r = signed_send(l, fd, buf, len, 0, NULL, 0);
    release(l);
    return r;
}

static ssize_t in_recvmsg(int fd, struct msghdr *msg, int flags) {
    Link *l = inline_link(fd);
    return l == NULL ? recvmsg(fd, msg, flags) : refused(l, fd, 1);
}

static int in_recvmmsg(int fd, struct mmsghdr *v, unsigned int n, int flags,
                       struct timespec *timeout) {
    Link *l = inline_link(fd);
    return l == NULL ? recvmmsg(fd, v, n, flags, timeout) : (int)refused(l, fd, 1);
}

static ssize_t in_sendmsg(int fd, const struct msghdr *msg, int flags) {
    Link *l = inline_link(fd);
    return l == NULL ? sendmsg(fd, msg, flags) : refused(l, fd, 0);
}

static int in_sendmmsg(int fd, struct mmsghdr *v, unsigned int n, int flags) {
    Link *l = inline_link(fd);
    return l == NULL ? sendmmsg(fd, v, n, flags) : (int)refused(l, fd, 0);
}

static ssize_t in_writev(int fd, const struct iovec *iov, int n) {
    Link *l = inline_link(fd);
    return l == NULL ? writev(fd, iov, n) : refused(l, fd, 0);
}

static const struct {
    const char *name;
    void *fn;
    int required; /* MAVSDK's UDP connection reads and writes with these two */
} REDIRECTS[] = {
    {"recvfrom", (void *)in_recvfrom, 1}, {"sendto", (void *)in_sendto, 1},
    {"recv", (void *)in_recv, 0},         {"send", (void *)in_send, 0},
    {"read", (void *)in_read, 0},         {"write", (void *)in_write, 0},
    {"recvmsg", (void *)in_recvmsg, 0},   {"recvmmsg", (void *)in_recvmmsg, 0},
    {"sendmsg", (void *)in_sendmsg, 0},   {"sendmmsg", (void *)in_sendmmsg, 0},
    {"writev", (void *)in_writev, 0},
};
#define N_REDIRECTS (sizeof REDIRECTS / sizeof REDIRECTS[0])

#if defined(__x86_64__)
#define R_SLOT(t) ((t) == R_X86_64_JUMP_SLOT || (t) == R_X86_64_GLOB_DAT)
#else
#define R_SLOT(t) ((t) == R_AARCH64_JUMP_SLOT || (t) == R_AARCH64_GLOB_DAT)
#endif

typedef struct {
    int objects;           /* libcmavsdk objects seen */
    int found[N_REDIRECTS]; /* slots redirected, per function */
    int failed;
} redirect_result_t;

static int redirect_slot(void **slot, void *fn, ElfW(Addr) relro_lo, ElfW(Addr) relro_hi) {
    long page = sysconf(_SC_PAGESIZE);
    uintptr_t start = (uintptr_t)slot & ~(uintptr_t)(page - 1);
    size_t span = (uintptr_t)(slot + 1) - start > (size_t)page ? 2 * (size_t)page : (size_t)page;
    if (mprotect((void *)start, span, PROT_READ | PROT_WRITE) != 0) return -1;
    __atomic_store_n(slot, fn, __ATOMIC_RELEASE);
    if ((ElfW(Addr))slot >= relro_lo && (ElfW(Addr))slot < relro_hi)
        mprotect((void *)start, span, PROT_READ); /* read-only again, as the loader left it */
    return 0;
}

static void redirect_relocations(const ElfW(Rela) *r, size_t bytes, ElfW(Addr) base,
                                 const ElfW(Sym) *symtab, const char *strtab, ElfW(Addr) lo,
                                 ElfW(Addr) hi, redirect_result_t *res) {
    for (size_t i = 0; r != NULL && i < bytes / sizeof *r; i++) {
        if (!R_SLOT(ELF64_R_TYPE(r[i].r_info))) continue;
        const char *name = strtab + symtab[ELF64_R_SYM(r[i].r_info)].st_name;
        for (size_t k = 0; k < N_REDIRECTS; k++)
            if (strcmp(name, REDIRECTS[k].name) == 0) {
                if (redirect_slot((void **)(base + r[i].r_offset), REDIRECTS[k].fn, lo, hi) != 0)
                    res->failed = 1;
                else
                    res->found[k]++;
            }
    }
}

static int redirect_object(struct dl_phdr_info *info, size_t size, void *data) {
    redirect_result_t *res = data;
    (void)size;
    if (info->dlpi_name == NULL || strstr(info->dlpi_name, "libcmavsdk") == NULL) return 0;
    ElfW(Addr) base = info->dlpi_addr, lo = 0, hi = 0;
    const ElfW(Dyn) *dyn = NULL;
    for (int i = 0; i < info->dlpi_phnum; i++) {
        if (info->dlpi_phdr[i].p_type == PT_DYNAMIC)
            dyn = (const ElfW(Dyn) *)(base + info->dlpi_phdr[i].p_vaddr);
        if (info->dlpi_phdr[i].p_type == PT_GNU_RELRO) {
            lo = base + info->dlpi_phdr[i].p_vaddr;
            hi = lo + info->dlpi_phdr[i].p_memsz;
        }
    }
    if (dyn == NULL) return 0;
    res->objects++;
    const ElfW(Sym) *symtab = NULL;
    const char *strtab = NULL;
    const ElfW(Rela) *jmprel = NULL, *rela = NULL;
    size_t jmprel_bytes = 0, rela_bytes = 0;
    /* The loader has made these addresses absolute in place, or left them relative. */
#define AT(p) ((p) < base ? (p) + base : (p))
    for (; dyn->d_tag != DT_NULL; dyn++) {
        switch (dyn->d_tag) {
        case DT_SYMTAB: symtab = (const ElfW(Sym) *)AT(dyn->d_un.d_ptr); break;
        case DT_STRTAB: strtab = (const char *)AT(dyn->d_un.d_ptr); break;
        case DT_JMPREL: jmprel = (const ElfW(Rela) *)AT(dyn->d_un.d_ptr); break;
        case DT_PLTRELSZ: jmprel_bytes = dyn->d_un.d_val; break;
        case DT_RELA: rela = (const ElfW(Rela) *)AT(dyn->d_un.d_ptr); break;
        case DT_RELASZ: rela_bytes = dyn->d_un.d_val; break;
        default: break;
        }
    }
#undef AT
    if (symtab == NULL || strtab == NULL) return 0;
    redirect_relocations(jmprel, jmprel_bytes, base, symtab, strtab, lo, hi, res);
    redirect_relocations(rela, rela_bytes, base, symtab, strtab, lo, hi, res);
    return 0;
}

/* libcmavsdk's socket calls through here, once: 1, or -1 where they cannot all be. */
static int redirect_mavsdk(void) {
    if (REDIRECTED != 0) return REDIRECTED;
    redirect_result_t res;
    memset(&res, 0, sizeof res);
    dl_iterate_phdr(redirect_object, &res);
    int ok = res.objects == 1 && !res.failed;
    for (size_t k = 0; k < N_REDIRECTS; k++)
        if (REDIRECTS[k].required && res.found[k] == 0) ok = 0;
    REDIRECTED = ok ? 1 : -1;
    return REDIRECTED;
}

#else
static int redirect_mavsdk(void) { return -1; }
#endif

/* From now on MAVSDK's socket bound to `port` is this link's: verified in, signed out. */
static PyObject *Link_enter(Link *l, PyObject *args) {
    int port;
    if (!PyArg_ParseTuple(args, "i", &port)) return NULL;
    if (l->running || l->inline_port) {
        PyErr_SetString(PyExc_RuntimeError, "the link is carried already");
        return NULL;
    }
    pthread_mutex_lock(&INLINE_LOCK);
    int redirected = redirect_mavsdk(), room = N_INLINE < MAX_INLINE;
    if (redirected == 1 && room) {
        l->inline_port = port;
        Py_INCREF(l); /* held while MAVSDK's threads may call into it */
        INLINE[N_INLINE] = l;
        __atomic_store_n(&N_INLINE, N_INLINE + 1, __ATOMIC_RELEASE);
    }
    pthread_mutex_unlock(&INLINE_LOCK);
    if (redirected != 1 || !room) {
        PyErr_SetString(PyExc_OSError, redirected != 1 ? "MAVSDK's socket calls cannot be "
                                                         "redirected" : "too many inline links");
        return NULL;
    }
    Py_RETURN_NONE;
}

/* MAVSDK's socket is its own again (unsigned, unverified: call it as MAVSDK goes) and no call
 * is inside the link any more. */
static PyObject *Link_leave(Link *l, PyObject *unused) {
    (void)unused;
    if (!l->inline_port) Py_RETURN_NONE;
    pthread_mutex_lock(&INLINE_LOCK);
    for (int i = 0; i < N_INLINE; i++)
        if (INLINE[i] == l) {
            INLINE[i] = INLINE[N_INLINE - 1];
            __atomic_store_n(&N_INLINE, N_INLINE - 1, __ATOMIC_RELEASE);
            break;
        }
    pthread_mutex_unlock(&INLINE_LOCK);
    Py_BEGIN_ALLOW_THREADS
    while (__atomic_load_n(&l->in_use, __ATOMIC_ACQUIRE) > 0) sched_yield();
    Py_END_ALLOW_THREADS
    l->inline_port = 0;
    Py_DECREF(l);
    Py_RETURN_NONE;
}

/* ---- Python --------------------------------------------------------------------------- */
static int parse_peer(PyObject *item, struct sockaddr_in *sa) {
    const char *host;
    int port;
    if (!PyArg_ParseTuple(item, "si", &host, &port)) return -1;
    memset(sa, 0, sizeof *sa);
    sa->sin_family = AF_INET;
    sa->sin_port = htons((uint16_t)port);
    if (inet_pton(AF_INET, host, &sa->sin_addr) != 1) {
        PyErr_Format(PyExc_ValueError, "not an IPv4 address: %s", host);
        return -1;
    }
    return 0;
}

static int Link_init(Link *l, PyObject *args, PyObject *kw) {
    static char *names[] = {"fd", "key", "link_id", "ticks", "clock", "streams", "peers",
                            "learn_peers", NULL};
    Py_buffer key;
    long long ticks, clock;
    int link_id, learn;
    PyObject *streams, *peers;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "iy*iLLO!O!p", names, &l->fd, &key, &link_id,
                                     &ticks, &clock, &PyDict_Type, &streams, &PyList_Type, &peers,
                                     &learn))
        return -1;
    if (key.len != 32) {
        PyBuffer_Release(&key);
        PyErr_SetString(PyExc_ValueError, "the key is 32 bytes");
        return -1;
    }
    memcpy(l->key, key.buf, 32);
    PyBuffer_Release(&key);
    l->link_id = (uint8_t)link_id;
    l->ticks = ticks;
    l->vclock = clock;
    l->learn_peers = learn;
    PyObject *k, *v;
    Py_ssize_t pos = 0;
    while (PyDict_Next(streams, &pos, &k, &v)) {
        int s, c, lid;
        if (!PyArg_ParseTuple(k, "iii", &s, &c, &lid)) return -1;
        int slot = stream_find(l, (uint32_t)(s & 0xFF) << 16 | (uint32_t)(c & 0xFF) << 8 |
                                      (uint32_t)(lid & 0xFF), 1);
        long long last = PyLong_AsLongLong(v);
        if (last == -1 && PyErr_Occurred()) return -1;
        if (slot >= 0) l->stream_last[slot] = last;
    }
    l->n_peers = 0;
    for (Py_ssize_t p = 0; p < PyList_GET_SIZE(peers) && l->n_peers < MAX_PEERS; p++)
        if (parse_peer(PyList_GET_ITEM(peers, p), &l->peers[l->n_peers++]) < 0) return -1;
    return PyErr_Occurred() ? -1 : 0;
}

static PyObject *Link_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    Link *l = (Link *)type->tp_alloc(type, 0); /* zeroed */
    if (l != NULL) {
        pthread_mutex_init(&l->verify_lock, NULL);
        pthread_mutex_init(&l->send_lock, NULL);
    }
    return (PyObject *)l;
}

static PyObject *Link_start(Link *l, PyObject *args) {
    unsigned long long mavsdk, pass, subscribe, unsubscribe;
    if (!PyArg_ParseTuple(args, "KKKK", &mavsdk, &pass, &subscribe, &unsubscribe)) return NULL;
    if (l->running) Py_RETURN_NONE;
    l->mavsdk = (void *)mavsdk;
    l->pass = (pass_fn_t)pass;
    l->subscribe = (subscribe_fn_t)subscribe;
    l->unsubscribe = (unsubscribe_fn_t)unsubscribe;
    l->stopping = 0;
    Py_BEGIN_ALLOW_THREADS
    l->subscription = l->subscribe(l->mavsdk, on_mavsdk_bytes, l);
    Py_END_ALLOW_THREADS
    if (pthread_create(&l->thread, NULL, read_link, l) != 0) {
        l->unsubscribe(l->mavsdk, l->subscription);
        return PyErr_SetFromErrno(PyExc_OSError);
    }
    l->running = 1;
    Py_RETURN_NONE;
}

/* MAVSDK sends nothing more through us, the reading thread has ended: the caller may then
 * close the socket and destroy MAVSDK. `wake` is the socket's own address. */
static PyObject *Link_stop(Link *l, PyObject *args) {
    PyObject *wake;
    struct sockaddr_in self_addr;
    if (!PyArg_ParseTuple(args, "O", &wake) || parse_peer(wake, &self_addr) < 0) return NULL;
    if (!l->running) Py_RETURN_NONE;
    Py_BEGIN_ALLOW_THREADS
    l->unsubscribe(l->mavsdk, l->subscription);
    l->stopping = 1;
    sendto(l->fd, "", 0, MSG_DONTWAIT, (struct sockaddr *)&self_addr, sizeof self_addr);
    pthread_join(l->thread, NULL);
    Py_END_ALLOW_THREADS
    l->running = 0;
    Py_RETURN_NONE;
}

static PyObject *id_set(const uint8_t bits[32]) {
    PyObject *out = PySet_New(NULL);
    for (int i = 0; out != NULL && i < 256; i++)
        if (bits[i >> 3] & (1 << (i & 7))) {
            PyObject *n = PyLong_FromLong(i);
            if (n == NULL || PySet_Add(out, n) < 0) Py_CLEAR(out);
            Py_XDECREF(n);
        }
    return out;
}

/* What the link saw so far: counts by verdict, the verifier's streams and clock, the signing
 * clock, who signed and who did not — relay.py folds them into its own state. */
static PyObject *Link_state(Link *l, PyObject *unused) {
    PyObject *counts = PyDict_New(), *streams = PyDict_New();
    if (counts == NULL || streams == NULL) goto fail;
    pthread_mutex_lock(&l->send_lock);
    int64_t ticks = l->ticks;
    pthread_mutex_unlock(&l->send_lock);
    /* Under the lock throughout: the reading thread never takes the GIL, so it only waits. */
    pthread_mutex_lock(&l->verify_lock);
    uint64_t c[N_VERDICTS];
    memcpy(c, l->counts, sizeof c);
    int64_t vclock = l->vclock;
    uint8_t signed_ids[32], unsigned_ids[32];
    memcpy(signed_ids, l->signed_ids, 32);
    memcpy(unsigned_ids, l->unsigned_ids, 32);
    for (int v = 0; v < N_VERDICTS; v++) {
        PyObject *n = PyLong_FromUnsignedLongLong(c[v]);
        if (n == NULL || PyDict_SetItemString(counts, VERDICT_NAMES[v], n) < 0) {
            Py_XDECREF(n);
            goto fail;
        }
        Py_DECREF(n);
    }
    for (int s = 0; s < STREAM_SLOTS; s++) {
        if (!l->stream_key[s] || l->stream_last[s] < 0) continue;
        uint32_t k = l->stream_key[s] - 1;
        PyObject *key = Py_BuildValue("(iii)", k >> 16, (k >> 8) & 0xFF, k & 0xFF);
        PyObject *val = PyLong_FromLongLong(l->stream_last[s]);
        int bad = key == NULL || val == NULL || PyDict_SetItem(streams, key, val) < 0;
        Py_XDECREF(key);
        Py_XDECREF(val);
        if (bad) {
            pthread_mutex_unlock(&l->verify_lock);
            goto fail;
        }
    }
    pthread_mutex_unlock(&l->verify_lock);
    return Py_BuildValue("{sNsNsLsLsNsNsK}", "counts", counts, "streams", streams, "ticks",
                         (long long)ticks, "clock", (long long)vclock, "signed_ids",
                         id_set(signed_ids), "unsigned_ids", id_set(unsigned_ids),
                         "refused_calls", (unsigned long long)__atomic_load_n(
                             &l->refused_calls, __ATOMIC_RELAXED));
fail:
    Py_XDECREF(counts);
    Py_XDECREF(streams);
    return NULL;
}

typedef size_t (*pass_through_t)(Link *, const uint8_t *, size_t, uint8_t *);

/* For the cross-check against mavsign.py: one datagram through the verifier or the signer,
 * no thread, no socket. */
static PyObject *one_datagram(Link *l, PyObject *args, pass_through_t fn, pthread_mutex_t *lock) {
    Py_buffer d;
    if (!PyArg_ParseTuple(args, "y*", &d)) return NULL;
    uint8_t *out = malloc(signed_capacity((size_t)d.len));
    if (out == NULL) {
        PyBuffer_Release(&d);
        return PyErr_NoMemory();
    }
    pthread_mutex_lock(lock);
    size_t o = fn(l, d.buf, (size_t)d.len, out);
    pthread_mutex_unlock(lock);
    PyObject *res = PyBytes_FromStringAndSize((char *)out, (Py_ssize_t)o);
    free(out);
    PyBuffer_Release(&d);
    return res;
}

static PyObject *Link_verify(Link *l, PyObject *args) {
    return one_datagram(l, args, verify_into, &l->verify_lock);
}

static PyObject *Link_sign(Link *l, PyObject *args) {
    return one_datagram(l, args, sign_datagram, &l->send_lock);
}

static void Link_dealloc(Link *l) {
    memset(l->key, 0, sizeof l->key); /* never while inline: entering holds a reference */
    if (l->running) {
        /* relay.py always stops it before MAVSDK goes; should that ever not have happened,
         * MAVSDK may still call on_mavsdk_bytes and the thread may still run: leave the memory
         * to them (the process is ending) rather than free it under them. */
        l->stopping = 1;
        return;
    }
    pthread_mutex_destroy(&l->verify_lock);
    pthread_mutex_destroy(&l->send_lock);
    Py_TYPE(l)->tp_free((PyObject *)l);
}

static PyMethodDef Link_methods[] = {
    {"start", (PyCFunction)Link_start, METH_VARARGS,
     "start(mavsdk, pass_fn, subscribe_fn, unsubscribe_fn): take MAVSDK's raw link over"},
    {"stop", (PyCFunction)Link_stop, METH_VARARGS,
     "stop((host, port)): unsubscribe and end the reading thread (woken at that address)"},
    {"enter", (PyCFunction)Link_enter, METH_VARARGS,
     "enter(port): MAVSDK's own socket on that port is verified and signed inline"},
    {"leave", (PyCFunction)Link_leave, METH_NOARGS, "leave(): MAVSDK's socket is its own again"},
    {"state", (PyCFunction)Link_state, METH_NOARGS, "counts, streams, clocks, system ids"},
    {"verify", (PyCFunction)Link_verify, METH_VARARGS, "one datagram through the verifier"},
    {"sign", (PyCFunction)Link_sign, METH_VARARGS, "one datagram through the signer"},
    {NULL, NULL, 0, NULL}};

static PyTypeObject LinkType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rtlctl.vehicle.signing._fastlink.Link",
    .tp_basicsize = sizeof(Link),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A signed UDP link between MAVSDK's raw:// connection and the vehicles.",
    .tp_new = Link_new,
    .tp_init = (initproc)Link_init,
    .tp_dealloc = (destructor)Link_dealloc,
    .tp_methods = Link_methods,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_fastlink",
                                    "The signing relay's data path outside Python.", -1, NULL};

PyMODINIT_FUNC PyInit__fastlink(void) {
    init_crc_deltas();
    if (PyType_Ready(&LinkType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    Py_INCREF(&LinkType);
    if (PyModule_AddObject(m, "Link", (PyObject *)&LinkType) < 0) {
        Py_DECREF(&LinkType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
