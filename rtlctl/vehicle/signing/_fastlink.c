/* The signing relay's data path once the vehicles are chosen, outside Python.
 *
 * Why: every frame that crosses from MAVSDK's C++ into Python and back costs a thread wake-up,
 * the GIL and two ctypes calls (about 60 us each way on a loopback link, docs/signing.md), so a
 * relay in Python makes a signed parameter round trip 1.5x an unsigned one. Here a reading
 * thread of its own verifies what the link brings and hands it to MAVSDK
 * (mavsdk_pass_received_raw_bytes), and MAVSDK's raw-bytes callback signs and sends on MAVSDK's
 * own thread: no frame enters Python.
 *
 * The rules are rtlctl/base/mavsign.py's (Verifier.filter, sign_frame, strip_signature), the
 * reference this file is cross-checked against frame by frame in tests/test_signing_fastlink.py;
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
    return Py_BuildValue("{sNsNsLsLsNsN}", "counts", counts, "streams", streams, "ticks",
                         (long long)ticks, "clock", (long long)vclock, "signed_ids",
                         id_set(signed_ids), "unsigned_ids", id_set(unsigned_ids));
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
    memset(l->key, 0, sizeof l->key);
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
