/* Shortest paths on the 8-connected grid graph of stepnav.planning.prior, and the iterations of
 * stepnav.planning.relax, compiled.
 *
 * The same results as the Python references in prior.py and relax.py, bit for bit:
 *
 * - dijkstra() settles nodes in the order of scipy.sparse.csgraph.dijkstra (its heap pops the
 *   least distance first and, among equal distances, the larger node index), scans the
 *   neighbour slots in the CSR order of GridGraph.matrix, and updates a predecessor only on a
 *   strict improvement, so that ties resolve as scipy resolves them. Edge weights must be
 *   positive, as GridGraph's are.
 * - k_shortest_paths() is prior.k_shortest_paths_reference step by step: the same spur
 *   bounds summed in the same order, the same queue keys (cost, ticket), the same lazy
 *   resolution by a search on the reduced graph, and numpy's pairwise summation where the
 *   reference calls ndarray.sum.
 * - relax() is relax_plan's loop: each float64 operation of its numpy expressions, in their
 *   order and association (built without FMA contraction, so each rounds as numpy's does).
 * - visible() is visibility.visible_cells_reference's ray casting, ray by ray: the same points
 *   (the rays' cosines and sines come from numpy), the same cells, the same first hit.
 *
 * Arrays come in through the buffer protocol (no numpy headers: the build environment has none).
 * A grid() capsule holds the checked neighbour table and the work buffers of one graph; the GIL
 * stays held, so calls on one capsule never overlap.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define SLOTS 8
#define NO_PRED (-9999)          /* scipy's predecessor of the root and of unreached nodes */
#define REACH 1e11               /* prior._REACH: a distance above it is "no path" */
#define NOT_QUEUED (-1)
#define SETTLED (-2)
#define OFF_PATH INT32_MAX
#define CAPSULE "stepnav.planning._gridpaths.grid"
#define MAX_SPREAD 1024.0        /* the largest edge weight over the least that Dial's buckets take */
#define MAX_BUCKETS 2048         /* enough for MAX_SPREAD */

typedef struct { int32_t off, len, dev; } PathRef;       /* nodes in the arena */
typedef struct { int32_t path, spur, u; uint8_t allowed; } Spur;
typedef struct { double key; int64_t ticket; int32_t kind, ref; } Entry;
enum { ENTRY_SPUR, ENTRY_PATH };

typedef struct { void *data; size_t size, cap; } Vec;    /* a growable array of one type */

typedef struct {
    int32_t n;
    int32_t *nbr;        /* (n, 8), the dummy node n off the grid */
    /* search buffers */
    double *dist;        /* n + 1 */
    int32_t *pred, *heap, *where, *order;
    uint8_t *done;
    int32_t heap_size;
    int32_t *head, *entry_node, *entry_next;  /* buckets: MAX_BUCKETS, 8n + 1 entries */
    /* marks, all clear between calls */
    int32_t *pos;        /* index of a node on the path being examined, OFF_PATH elsewhere */
    /* Yen's state, kept for the next call */
    Vec arena, accepted, costs, spurs, cands, queue, shared_rows, edges;
} Grid;

/* ---- small utilities ---------------------------------------------------------------------- */

static int vec_reserve(Vec *v, size_t item, size_t count) {
    if (v->size + count <= v->cap) return 0;
    size_t cap = v->cap ? v->cap : 64;
    while (cap < v->size + count) cap *= 2;
    void *p = realloc(v->data, cap * item);
    if (!p) { PyErr_NoMemory(); return -1; }
    v->data = p;
    v->cap = cap;
    return 0;
}

#define VEC_AT(v, type) ((type *)(v).data)

static void vec_free(Vec *v) { free(v->data); v->data = NULL; v->size = v->cap = 0; }

static void grid_free(Grid *g) {
    if (!g) return;
    free(g->nbr); free(g->dist); free(g->pred); free(g->heap); free(g->where); free(g->order);
    free(g->done); free(g->head); free(g->entry_node); free(g->entry_next); free(g->pos);
    vec_free(&g->arena); vec_free(&g->accepted); vec_free(&g->costs);
    vec_free(&g->spurs); vec_free(&g->cands); vec_free(&g->queue);
    vec_free(&g->shared_rows); vec_free(&g->edges);
    free(g);
}

static void capsule_free(PyObject *capsule) {
    grid_free((Grid *)PyCapsule_GetPointer(capsule, CAPSULE));
}

static Grid *grid_of(PyObject *capsule) {
    Grid *g = (Grid *)PyCapsule_GetPointer(capsule, CAPSULE);
    if (!g) {
        PyErr_Clear();
        PyErr_SetString(PyExc_ValueError, "grid must be a capsule made by _gridpaths.grid()");
    }
    return g;
}

typedef struct { const char *name, *codes; Py_ssize_t itemsize; } Kind;
static const Kind FLOAT64 = {"float64", "d", 8}, INT64 = {"int64", "lq", 8}, INT32 = {"int32", "i", 4},
                  UINT8 = {"uint8", "B?", 1};

/* A C-contiguous buffer of `kind` with `count` items (any number where count < 0);
 * ValueError naming `name` otherwise. */
static int get_array(PyObject *obj, const char *name, Kind kind, Py_ssize_t count, int writable,
                     Py_buffer *view) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        PyErr_Format(PyExc_ValueError, "%s must be a C-contiguous%s %s array", name,
                     writable ? " writable" : "", kind.name);
        return -1;
    }
    const char *f = view->format ? view->format : "B";
    if (*f == '<' || *f == '=' || *f == '@') f++;
    if (view->itemsize != kind.itemsize || !f[0] || f[1] || !strchr(kind.codes, f[0])) {
        PyErr_Format(PyExc_ValueError, "%s must be a %s array, got format '%s'", name, kind.name,
                     view->format ? view->format : "B");
        PyBuffer_Release(view);
        return -1;
    }
    if (count >= 0 && view->len != count * kind.itemsize) {
        PyErr_Format(PyExc_ValueError, "%s must hold %zd items, got %zd", name, count,
                     view->len / kind.itemsize);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* Predecessors must be node indices or NO_PRED, so that no walk along them leaves the arrays. */
static int check_pred(const Grid *g, const int32_t *pred, const char *name) {
    for (int32_t v = 0; v < g->n; v++) {
        if (pred[v] != NO_PRED && (pred[v] < 0 || pred[v] >= g->n)) {
            PyErr_Format(PyExc_ValueError, "%s must hold node indices or -9999, got %d at %d",
                         name, pred[v], v);
            return -1;
        }
    }
    return 0;
}

/* ---- Dijkstra ------------------------------------------------------------------------------ */

/* Nodes settle in scipy's order: least distance first and, among equal distances, the larger
 * index. Each offer exceeds its scanner's distance by at least the least edge weight, so with
 * buckets a little narrower than that, no scan changes a node of its own bucket: a bucket
 * holds final distances when it is reached and, sorted in that order, is scanned just as
 * scipy pops it (Dial's algorithm). Weights too uneven for a short circular bucket array take
 * a binary heap instead, in the same order. */

typedef struct { int dial; double inv; int32_t buckets; } Plan;

static Plan plan_for(const double *w, size_t count) {
    double lo[4] = {INFINITY, INFINITY, INFINITY, INFINITY}, hi[4] = {0, 0, 0, 0};
    size_t i = 0;
    for (; i + 4 <= count; i += 4)  /* four lanes: independent, so they pipeline */
        for (int j = 0; j < 4; j++) {
            double x = w[i + j], y = x < INFINITY ? x : 0.0;
            lo[j] = x < lo[j] ? x : lo[j];
            hi[j] = y > hi[j] ? y : hi[j];
        }
    for (; i < count; i++) {
        double x = w[i], y = x < INFINITY ? x : 0.0;
        lo[0] = x < lo[0] ? x : lo[0];
        hi[0] = y > hi[0] ? y : hi[0];
    }
    double least = fmin(fmin(lo[0], lo[1]), fmin(lo[2], lo[3]));
    double most = fmax(fmax(hi[0], hi[1]), fmax(hi[2], hi[3]));
    Plan plan = {0, 0.0, 0};
    /* the margin keeps every offer in a later bucket through the rounding of d * inv */
    if (least > 0 && most / least <= MAX_SPREAD) {
        plan.dial = 1;
        plan.inv = least < INFINITY ? (1.0 + 1e-6) / least : 0.0;
        int32_t b = 4;
        while (b < most * plan.inv + 3) b *= 2;
        plan.buckets = b;
    }
    return plan;
}

/* scipy's pop order */
static inline int precedes(const double *d, int32_t a, int32_t b) {
    return d[a] < d[b] || (d[a] == d[b] && a > b);
}

static inline void heap_place(Grid *g, int32_t i, int32_t v) { g->heap[i] = v; g->where[v] = i; }

static void sift_up(Grid *g, const double *d, int32_t i) {
    int32_t v = g->heap[i];
    while (i > 0) {
        int32_t parent = (i - 1) >> 1, pv = g->heap[parent];
        if (!precedes(d, v, pv)) break;
        heap_place(g, i, pv);
        i = parent;
    }
    heap_place(g, i, v);
}

static int32_t heap_pop(Grid *g, const double *d) {
    int32_t top = g->heap[0], last = g->heap[--g->heap_size], i = 0, size = g->heap_size;
    if (size) {
        for (;;) {
            int32_t c = 2 * i + 1;
            if (c >= size) break;
            if (c + 1 < size && precedes(d, g->heap[c + 1], g->heap[c])) c++;
            if (!precedes(d, g->heap[c], last)) break;
            heap_place(g, i, g->heap[c]);
            i = c;
        }
        heap_place(g, i, last);
    }
    return top;
}

typedef struct {
    const double *w;
    const Plan *plan;
    double limit;
    const int32_t *blocked;      /* nodes left out of the graph */
    int32_t n_blocked;
    const int32_t *stops;        /* with them, the search ends as described at dijkstra_run */
    int n_stops;
} Search;

/* Whether the search is over once v settles: with stops, when v lies beyond REACH (so does
 * all that follows) or the last stop has settled. */
static inline int finished(const Search *q, const double *dist, int32_t v, int *left) {
    if (!q->stops) return 0;
    if (!(dist[v] < REACH)) return 1;
    for (int k = 0; k < q->n_stops; k++) *left -= q->stops[k] == v;
    return *left == 0;
}

/* The dummy node n and blocked nodes hold -inf, which refuses every offer. */
static void start(Grid *g, const Search *q, int32_t root, double *dist, int32_t *pred) {
    const int32_t n = g->n;
    for (int32_t v = 0; v < n; v++) { dist[v] = INFINITY; pred[v] = NO_PRED; }
    memset(g->done, 0, (size_t)n);
    dist[n] = -INFINITY;
    for (int32_t i = 0; i < q->n_blocked; i++) dist[q->blocked[i]] = -INFINITY;
    dist[root] = 0.0;
}

static void run_heap(Grid *g, const Search *q, int32_t root, double *dist, int32_t *pred) {
    const double limit = q->limit;
    int left = q->n_stops;
    for (int32_t v = 0; v < g->n; v++) g->where[v] = NOT_QUEUED;
    g->heap_size = 1;
    heap_place(g, 0, root);
    while (g->heap_size) {
        int32_t v = heap_pop(g, dist);
        g->where[v] = SETTLED;
        g->done[v] = 1;
        if (finished(q, dist, v, &left)) return;
        const double dv = dist[v];
        const int32_t *nv = g->nbr + (size_t)v * SLOTS;
        const double *wv = q->w + (size_t)v * SLOTS;
        for (int s = 0; s < SLOTS; s++) {
            int32_t u = nv[s];
            double offer = dv + wv[s];
            if (dist[u] > offer && offer <= limit) {
                dist[u] = offer;
                pred[u] = v;
                if (g->where[u] == NOT_QUEUED) {
                    g->where[u] = g->heap_size;
                    g->heap[g->heap_size++] = u;
                }
                sift_up(g, dist, g->where[u]);
            }
        }
    }
}

static void run_buckets(Grid *g, const Search *q, int32_t root, double *dist, int32_t *pred) {
    /* locals, not fields: the stores below could alias them and force reloads */
    const double limit = q->limit, inv = q->plan->inv;
    const int32_t mask = q->plan->buckets - 1, *nbr = g->nbr;
    const double *w = q->w;
    int32_t *head = g->head, *entry_node = g->entry_node, *entry_next = g->entry_next;
    int32_t *order = g->order;
    uint8_t *done = g->done;
    int left = q->n_stops;
    for (int32_t b = 0; b <= mask; b++) head[b] = -1;
    entry_node[0] = root;
    entry_next[0] = -1;
    head[0] = 0;
    int32_t n_entries = 1, taken = 0, empty_run = 0;
    for (int64_t k = 0; taken < n_entries && empty_run <= mask; k++) {
        int32_t slot = (int32_t)(k & mask), e = head[slot], m = 0;
        if (e < 0) { empty_run++; continue; }
        empty_run = 0;
        head[slot] = -1;
        for (; e >= 0; e = entry_next[e]) {
            int32_t v = entry_node[e], i;
            taken++;
            if (done[v]) continue;  /* an older offer, or one already settled */
            done[v] = 1;
            for (i = m++; i > 0 && precedes(dist, v, order[i - 1]); i--) order[i] = order[i - 1];
            order[i] = v;
        }
        for (int32_t i = 0; i < m; i++) {
            int32_t v = order[i];
            if (finished(q, dist, v, &left)) return;
            const double dv = dist[v];
            const int32_t *nv = nbr + (size_t)v * SLOTS;
            const double *wv = w + (size_t)v * SLOTS;
            for (int s = 0; s < SLOTS; s++) {
                int32_t u = nv[s];
                double offer = dv + wv[s];
                if (dist[u] > offer && offer <= limit) {
                    dist[u] = offer;
                    pred[u] = v;
                    int32_t b = (int32_t)((int64_t)(offer * inv) & mask);
                    entry_node[n_entries] = u;
                    entry_next[n_entries] = head[b];
                    head[b] = n_entries++;
                }
            }
        }
    }
}

/* Distances (dist has n + 1 entries) and predecessors from `root` over edges of weight
 * w[v*8+s] from v to nbr[v*8+s], offers above `limit` refused. g->done marks the nodes whose
 * distance is final; with stops, nothing else is to be read. */
static void dijkstra_run(Grid *g, const Search *q, int32_t root, double *dist, int32_t *pred) {
    start(g, q, root, dist, pred);
    if (q->plan->dial) run_buckets(g, q, root, dist, pred);
    else run_heap(g, q, root, dist, pred);
}

/* ---- Yen's K shortest loopless paths ------------------------------------------------------- */

/* numpy's float64 add.reduce of a contiguous array: 0 + pairwise sum in blocks of 8 */
static double pairwise_sum(const double *a, Py_ssize_t n) {
    if (n < 8) {
        double r = 0.0;
        for (Py_ssize_t i = 0; i < n; i++) r += a[i];
        return r;
    }
    if (n <= 128) {
        double r[8];
        Py_ssize_t i;
        for (int j = 0; j < 8; j++) r[j] = a[j];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++) r[j] += a[i + j];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++) res += a[i];
        return res;
    }
    Py_ssize_t half = n / 2;
    half -= half % 8;
    return pairwise_sum(a, half) + pairwise_sum(a + half, n - half);
}

static inline int slot_towards(const Grid *g, int32_t a, int32_t b) {
    const int32_t *na = g->nbr + (size_t)a * SLOTS;
    for (int s = 0; s < SLOTS; s++) if (na[s] == b) return s;
    return -1;
}

typedef struct {
    Grid *g;
    const double *w, *d_t;
    const int32_t *pred_t;
    int32_t target;
    int64_t ticket;
    Plan plan;           /* made at the first resolution: most calls need none */
    int planned;
} Yen;

static inline int32_t *path_nodes(Yen *y, const PathRef *p) {
    return VEC_AT(y->g->arena, int32_t) + p->off;
}

static int queue_push(Yen *y, double key, int64_t ticket, int32_t kind, int32_t ref) {
    Vec *q = &y->g->queue;
    if (vec_reserve(q, sizeof(Entry), 1) < 0) return -1;
    Entry *h = VEC_AT(*q, Entry), e = {key, ticket, kind, ref};
    size_t i = q->size++;
    while (i > 0) {
        size_t parent = (i - 1) / 2;
        if (h[parent].key < key || (h[parent].key == key && h[parent].ticket < ticket)) break;
        h[i] = h[parent];
        i = parent;
    }
    h[i] = e;
    return 0;
}

static Entry queue_pop(Yen *y) {
    Vec *q = &y->g->queue;
    Entry *h = VEC_AT(*q, Entry), top = h[0], last = h[--q->size];
    size_t i = 0, size = q->size;
    if (size) {
        for (;;) {
            size_t c = 2 * i + 1;
            if (c >= size) break;
            if (c + 1 < size && (h[c + 1].key < h[c].key
                                 || (h[c + 1].key == h[c].key && h[c + 1].ticket < h[c].ticket)))
                c++;
            if (!(h[c].key < last.key || (h[c].key == last.key && h[c].ticket < last.ticket)))
                break;
            h[i] = h[c];
            i = c;
        }
        h[i] = last;
    }
    return top;
}

/* Appends root[:keep] then the tree path from `u` to the target to the arena: its offset, or
 * -1 with ValueError when `pred` does not lead there. */
static int32_t append_path(Yen *y, const int32_t *root_src, int32_t keep, int32_t u,
                           const int32_t *pred, const char *pred_name) {
    Grid *g = y->g;
    int32_t depth = 0;
    for (int32_t v = u; v != y->target; v = pred[v]) {
        if (v < 0 || v >= g->n || ++depth > g->n) {
            PyErr_Format(PyExc_ValueError, "%s does not lead to the target", pred_name);
            return -1;
        }
    }
    size_t root_off = root_src ? (size_t)(root_src - VEC_AT(g->arena, int32_t)) : 0;
    if (vec_reserve(&g->arena, sizeof(int32_t), (size_t)keep + depth + 1) < 0) return -1;
    int32_t off = (int32_t)g->arena.size, *out = VEC_AT(g->arena, int32_t) + off;
    if (root_src) memcpy(out, VEC_AT(g->arena, int32_t) + root_off, sizeof(int32_t) * keep);
    int32_t *o = out + keep;
    for (int32_t v = u;; v = pred[v]) { *o++ = v; if (v == y->target) break; }
    g->arena.size += (size_t)keep + depth + 1;
    return off;
}

static int is_accepted(Yen *y, const int32_t *nodes, int32_t len) {
    const PathRef *acc = VEC_AT(y->g->accepted, PathRef);
    for (size_t a = 0; a < y->g->accepted.size; a++)
        if (acc[a].len == len && !memcmp(path_nodes(y, &acc[a]), nodes, sizeof(int32_t) * len))
            return 1;
    return 0;
}

/* The reference's spur_candidates: for each spur node p[i] (i >= first_spur) the best bound
 * over its allowed neighbours u, (root cost + w(p[i], u)) + d_t(u), queued with consecutive
 * tickets in the order of i. */
static int spur_candidates(Yen *y, int32_t path_id, int32_t first_spur) {
    Grid *g = y->g;
    PathRef p = VEC_AT(g->accepted, PathRef)[path_id];
    size_t n_acc = g->accepted.size;
    if (p.len < 2) return 0;
    /* room for every push below, so that nothing fails while nodes are marked */
    if (vec_reserve(&g->spurs, sizeof(Spur), (size_t)p.len) < 0
        || vec_reserve(&g->queue, sizeof(Entry), (size_t)p.len) < 0) return -1;
    if (vec_reserve(&g->shared_rows, sizeof(int32_t), n_acc) < 0) return -1;
    int32_t *shared = VEC_AT(g->shared_rows, int32_t);
    const int32_t *nodes = path_nodes(y, &p);
    const PathRef *acc = VEC_AT(g->accepted, PathRef);
    /* rows i below shared[a] have the prefix p[0..i] in common with accepted path a */
    for (size_t a = 0; a < n_acc; a++) {
        const int32_t *o = path_nodes(y, &acc[a]);
        int32_t common = (acc[a].len < p.len ? acc[a].len : p.len) - 1, r = 0;
        while (r < common && o[r] == nodes[r]) r++;
        shared[a] = r;
    }
    for (int32_t i = 0; i < p.len; i++) g->pos[nodes[i]] = i;
    double root_cost = 0.0;  /* the reference's cumsum, in the same order */
    int linked = 1;
    for (int32_t i = 0; i + 1 < p.len; i++) {
        int32_t s = nodes[i];
        const int32_t *ns = g->nbr + (size_t)s * SLOTS;
        const double *ws = y->w + (size_t)s * SLOTS;
        uint8_t allowed = 0;
        for (int k = 0; k < SLOTS; k++)
            if (ns[k] != g->n && g->pos[ns[k]] > i) allowed |= (uint8_t)(1u << k);
        for (size_t a = 0; a < n_acc; a++) {
            if (i >= shared[a]) continue;
            int k = slot_towards(g, s, path_nodes(y, &acc[a])[i + 1]);
            if (k >= 0) allowed &= (uint8_t)~(1u << k);
        }
        double best = INFINITY;
        int best_slot = 0;
        for (int k = 0; k < SLOTS; k++) {
            if (!(allowed >> k & 1)) continue;
            double bound = (root_cost + ws[k]) + y->d_t[ns[k]];
            if (bound < best) { best = bound; best_slot = k; }
        }
        if (isfinite(best) && best < REACH && i >= first_spur) {
            Spur sp = {path_id, i, ns[best_slot], allowed};
            VEC_AT(g->spurs, Spur)[g->spurs.size] = sp;
            queue_push(y, best, y->ticket++, ENTRY_SPUR, (int32_t)g->spurs.size++);
        }
        int next = slot_towards(g, s, nodes[i + 1]);
        if (next < 0) { linked = 0; break; }
        root_cost += ws[next];
    }
    for (int32_t i = 0; i < p.len; i++) g->pos[nodes[i]] = OFF_PATH;
    if (!linked) {
        PyErr_SetString(PyExc_ValueError, "pred_t links nodes that are not neighbours");
        return -1;
    }
    return 0;
}

/* Whether the tree path from u to the target avoids p[0..spur] (the bound is then exact). */
static int tree_path_avoids(Yen *y, const int32_t *nodes, int32_t spur, int32_t u) {
    Grid *g = y->g;
    for (int32_t i = 0; i <= spur; i++) g->pos[nodes[i]] = i;
    int avoids = 1;
    for (int32_t v = u, steps = 0; v >= 0 && steps <= g->n; v = y->pred_t[v], steps++)
        if (g->pos[v] != OFF_PATH) { avoids = 0; break; }
    for (int32_t i = 0; i <= spur; i++) g->pos[nodes[i]] = OFF_PATH;
    return avoids;
}

/* The reference's _resolve: the best spur from p[spur] on the graph without p[0..spur] and
 * with only the allowed neighbours, queued as a whole path; nothing when there is none. */
static int resolve(Yen *y, const Spur *sp) {
    Grid *g = y->g;
    PathRef p = VEC_AT(g->accepted, PathRef)[sp->path];
    const int32_t *nodes = path_nodes(y, &p);
    int32_t s = nodes[sp->spur], stops[SLOTS];
    const int32_t *ns = g->nbr + (size_t)s * SLOTS;
    int n_stops = 0;
    for (int k = 0; k < SLOTS; k++) if (sp->allowed >> k & 1) stops[n_stops++] = ns[k];
    if (!n_stops) return 0;
    /* the reference gives edges at the root prohibitive weights; leaving them out settles the
     * nodes within REACH in the same order with the same predecessors */
    if (!y->planned) {
        y->plan = plan_for(y->w, (size_t)g->n * SLOTS);
        y->planned = 1;
    }
    Search q = {y->w, &y->plan, INFINITY, nodes, sp->spur + 1, stops, n_stops};
    dijkstra_run(g, &q, y->target, g->dist, g->pred);

    const double *ws = y->w + (size_t)s * SLOTS;
    double best = INFINITY;
    int best_slot = -1;
    for (int k = 0; k < SLOTS; k++) {
        if (!(sp->allowed >> k & 1) || !g->done[ns[k]]) continue;
        double tot = ws[k] + g->dist[ns[k]];
        if (tot < best) { best = tot; best_slot = k; }
    }
    if (!(best < REACH)) return 0;
    if (vec_reserve(&g->edges, sizeof(double), (size_t)sp->spur) < 0) return -1;
    double *edge = VEC_AT(g->edges, double);
    nodes = path_nodes(y, &p);
    for (int32_t t = 0; t < sp->spur; t++)
        edge[t] = y->w[(size_t)nodes[t] * SLOTS + slot_towards(g, nodes[t], nodes[t + 1])];
    double cost = pairwise_sum(edge, sp->spur) + best;  /* the reference's ndarray.sum */

    if (vec_reserve(&g->cands, sizeof(PathRef), 1) < 0) return -1;
    int32_t off = append_path(y, nodes, sp->spur + 1, ns[best_slot], g->pred, "the reduced tree");
    if (off < 0) return -1;
    int32_t len = (int32_t)g->arena.size - off;
    PathRef cand = {off, len, sp->spur};
    VEC_AT(g->cands, PathRef)[g->cands.size] = cand;
    return queue_push(y, cost, y->ticket++, ENTRY_PATH, (int32_t)g->cands.size++);
}

static int accept(Yen *y, int32_t off, int32_t len, int32_t dev, double cost) {
    Grid *g = y->g;
    if (vec_reserve(&g->accepted, sizeof(PathRef), 1) < 0
        || vec_reserve(&g->costs, sizeof(double), 1) < 0) return -1;
    PathRef p = {off, len, dev};
    VEC_AT(g->accepted, PathRef)[g->accepted.size++] = p;
    VEC_AT(g->costs, double)[g->costs.size++] = cost;
    return spur_candidates(y, (int32_t)g->accepted.size - 1, dev);
}

static int yen(Yen *y, Py_ssize_t k, int32_t source) {
    Grid *g = y->g;
    g->arena.size = g->accepted.size = g->costs.size = 0;
    g->spurs.size = g->cands.size = g->queue.size = 0;
    y->ticket = 0;
    int32_t first = append_path(y, NULL, 0, source, y->pred_t, "pred_t");
    if (first < 0) return -1;
    if (accept(y, first, (int32_t)g->arena.size - first, 0, y->d_t[source]) < 0) return -1;
    while ((Py_ssize_t)g->accepted.size < k && g->queue.size) {
        Entry e = queue_pop(y);
        int32_t off, len, dev;
        if (e.kind == ENTRY_SPUR) {
            Spur sp = VEC_AT(g->spurs, Spur)[e.ref];
            PathRef root = VEC_AT(g->accepted, PathRef)[sp.path];
            if (!tree_path_avoids(y, path_nodes(y, &root), sp.spur, sp.u)) {
                if (resolve(y, &sp) < 0) return -1;
                continue;
            }
            size_t mark = g->arena.size;
            off = append_path(y, path_nodes(y, &root), sp.spur + 1, sp.u, y->pred_t, "pred_t");
            if (off < 0) return -1;
            len = (int32_t)(g->arena.size - mark);
            dev = sp.spur;
            if (is_accepted(y, VEC_AT(g->arena, int32_t) + off, len)) {
                g->arena.size = mark;
                continue;
            }
        } else {
            PathRef c = VEC_AT(g->cands, PathRef)[e.ref];
            off = c.off; len = c.len; dev = c.dev;
            if (is_accepted(y, VEC_AT(g->arena, int32_t) + off, len)) continue;
        }
        if (accept(y, off, len, dev, e.key) < 0) return -1;
    }
    return 0;
}

/* ---- Python entry points ------------------------------------------------------------------- */

static PyObject *py_grid(PyObject *self, PyObject *args) {
    PyObject *nbr_obj;
    if (!PyArg_ParseTuple(args, "O:grid", &nbr_obj)) return NULL;
    Py_buffer nb;
    if (get_array(nbr_obj, "nbr", INT64, -1, 0, &nb) < 0) return NULL;
    Py_ssize_t count = nb.len / 8;
    if (count == 0 || count % SLOTS || count / SLOTS > INT32_MAX / 2) {
        PyBuffer_Release(&nb);
        PyErr_SetString(PyExc_ValueError, "nbr must have shape (n, 8) with n >= 1");
        return NULL;
    }
    int32_t n = (int32_t)(count / SLOTS);
    const int64_t *src = nb.buf;
    for (Py_ssize_t i = 0; i < count; i++) {
        if (src[i] < -1 || src[i] >= n) {
            PyBuffer_Release(&nb);
            PyErr_Format(PyExc_ValueError, "nbr must hold node indices or -1, got %lld",
                         (long long)src[i]);
            return NULL;
        }
    }
    Grid *g = calloc(1, sizeof(Grid));
    if (g) {
        g->n = n;
        g->nbr = malloc(sizeof(int32_t) * count);
        g->dist = malloc(sizeof(double) * ((size_t)n + 1));
        g->pred = malloc(sizeof(int32_t) * n);
        g->heap = malloc(sizeof(int32_t) * n);
        g->where = malloc(sizeof(int32_t) * n);
        g->order = malloc(sizeof(int32_t) * n);
        g->done = malloc((size_t)n);
        g->head = malloc(sizeof(int32_t) * MAX_BUCKETS);
        g->entry_node = malloc(sizeof(int32_t) * ((size_t)count + 1));
        g->entry_next = malloc(sizeof(int32_t) * ((size_t)count + 1));
        g->pos = malloc(sizeof(int32_t) * n);
    }
    if (!g || !g->nbr || !g->dist || !g->pred || !g->heap || !g->where || !g->order || !g->done
        || !g->head || !g->entry_node || !g->entry_next || !g->pos) {
        PyBuffer_Release(&nb);
        grid_free(g);
        return PyErr_NoMemory();
    }
    for (Py_ssize_t i = 0; i < count; i++) g->nbr[i] = src[i] < 0 ? n : (int32_t)src[i];
    for (int32_t v = 0; v < n; v++) g->pos[v] = OFF_PATH;
    PyBuffer_Release(&nb);
    PyObject *capsule = PyCapsule_New(g, CAPSULE, capsule_free);
    if (!capsule) grid_free(g);
    return capsule;
}

static int node_arg(Py_ssize_t v, int32_t n, const char *name) {
    if (v < 0 || v >= n) {
        PyErr_Format(PyExc_ValueError, "%s must be a node index in [0, %d), got %zd", name, n, v);
        return -1;
    }
    return 0;
}

static PyObject *py_dijkstra(PyObject *self, PyObject *args) {
    PyObject *cap, *w_obj, *d_obj, *p_obj;
    Py_ssize_t root;
    double limit;
    if (!PyArg_ParseTuple(args, "OOndOO:dijkstra", &cap, &w_obj, &root, &limit, &d_obj, &p_obj))
        return NULL;
    Grid *g = grid_of(cap);
    if (!g || node_arg(root, g->n, "source") < 0) return NULL;
    if (!(limit >= 0)) return PyErr_Format(PyExc_ValueError, "limit must be >= 0, got %g", limit);
    Py_buffer w, d, p;
    if (get_array(w_obj, "w_slot", FLOAT64, (Py_ssize_t)g->n * SLOTS, 0, &w) < 0) return NULL;
    if (get_array(d_obj, "dist", FLOAT64, g->n, 1, &d) < 0) { PyBuffer_Release(&w); return NULL; }
    if (get_array(p_obj, "pred", INT32, g->n, 1, &p) < 0) {
        PyBuffer_Release(&w); PyBuffer_Release(&d); return NULL;
    }
    Plan plan = plan_for(w.buf, (size_t)g->n * SLOTS);
    Search q = {w.buf, &plan, limit, NULL, 0, NULL, 0};
    dijkstra_run(g, &q, (int32_t)root, g->dist, p.buf);
    memcpy(d.buf, g->dist, sizeof(double) * g->n);
    PyBuffer_Release(&w); PyBuffer_Release(&d); PyBuffer_Release(&p);
    Py_RETURN_NONE;
}

static PyObject *py_slot_weights(PyObject *self, PyObject *args) {
    PyObject *cap, *c_obj, *l_obj, *w_obj;
    if (!PyArg_ParseTuple(args, "OOOO:slot_weights", &cap, &c_obj, &l_obj, &w_obj)) return NULL;
    Grid *g = grid_of(cap);
    if (!g) return NULL;
    Py_buffer c, l, w;
    if (get_array(c_obj, "cost", FLOAT64, g->n, 0, &c) < 0) return NULL;
    if (get_array(l_obj, "lengths", FLOAT64, SLOTS, 0, &l) < 0) { PyBuffer_Release(&c); return NULL; }
    if (get_array(w_obj, "w_slot", FLOAT64, (Py_ssize_t)g->n * SLOTS, 1, &w) < 0) {
        PyBuffer_Release(&c); PyBuffer_Release(&l); return NULL;
    }
    const double *cost = c.buf, *len = l.buf;
    double *out = w.buf;
    for (int32_t v = 0; v < g->n; v++) {
        const int32_t *nv = g->nbr + (size_t)v * SLOTS;
        for (int s = 0; s < SLOTS; s++) {
            /* GridGraph.slot_weights' operations in its order; off the grid the neighbour's
             * cost is inf there too */
            double other = nv[s] == g->n ? INFINITY : cost[nv[s]];
            out[(size_t)v * SLOTS + s] = (0.5 * (cost[v] + other)) * len[s];
        }
    }
    PyBuffer_Release(&c); PyBuffer_Release(&l); PyBuffer_Release(&w);
    Py_RETURN_NONE;
}

/* (nodes, sizes, costs): the paths' nodes end to end as int64 bytes, their node counts, and
 * their energies */
static PyObject *paths_result(Grid *g) {
    size_t total = 0, n_paths = g->accepted.size;
    const PathRef *acc = VEC_AT(g->accepted, PathRef);
    for (size_t a = 0; a < n_paths; a++) total += acc[a].len;
    PyObject *nodes = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)(total * sizeof(int64_t)));
    PyObject *sizes = PyList_New((Py_ssize_t)n_paths), *costs = PyList_New((Py_ssize_t)n_paths);
    if (!nodes || !sizes || !costs) goto fail;
    int64_t *out = (int64_t *)PyBytes_AS_STRING(nodes);
    for (size_t a = 0; a < n_paths; a++) {
        const int32_t *src = VEC_AT(g->arena, int32_t) + acc[a].off;
        for (int32_t t = 0; t < acc[a].len; t++) *out++ = src[t];
        PyObject *len = PyLong_FromLong(acc[a].len);
        PyObject *cost = PyFloat_FromDouble(VEC_AT(g->costs, double)[a]);
        if (!len || !cost) { Py_XDECREF(len); Py_XDECREF(cost); goto fail; }
        PyList_SET_ITEM(sizes, (Py_ssize_t)a, len);
        PyList_SET_ITEM(costs, (Py_ssize_t)a, cost);
    }
    return Py_BuildValue("(NNN)", nodes, sizes, costs);
fail:
    Py_XDECREF(nodes); Py_XDECREF(sizes); Py_XDECREF(costs);
    return NULL;
}

/* The reference's answer from the target itself: the one-node path, at no cost. */
static int single_path(Grid *g, int32_t v) {
    if (vec_reserve(&g->arena, sizeof(int32_t), 1) < 0
        || vec_reserve(&g->accepted, sizeof(PathRef), 1) < 0
        || vec_reserve(&g->costs, sizeof(double), 1) < 0) return -1;
    PathRef only = {0, 1, 0};
    VEC_AT(g->arena, int32_t)[g->arena.size++] = v;
    VEC_AT(g->accepted, PathRef)[g->accepted.size++] = only;
    VEC_AT(g->costs, double)[g->costs.size++] = 0.0;
    return 0;
}

static PyObject *py_k_shortest_paths(PyObject *self, PyObject *args) {
    PyObject *cap, *w_obj, *d_obj, *p_obj;
    Py_ssize_t source, target, k;
    if (!PyArg_ParseTuple(args, "OOnnnOO:k_shortest_paths", &cap, &w_obj, &source, &target, &k,
                          &d_obj, &p_obj))
        return NULL;
    Grid *g = grid_of(cap);
    if (!g || node_arg(source, g->n, "source") < 0 || node_arg(target, g->n, "target") < 0)
        return NULL;
    Py_buffer w, d, p;
    if (get_array(w_obj, "w_slot", FLOAT64, (Py_ssize_t)g->n * SLOTS, 0, &w) < 0) return NULL;
    if (get_array(d_obj, "d_t", FLOAT64, g->n, 0, &d) < 0) { PyBuffer_Release(&w); return NULL; }
    if (get_array(p_obj, "pred_t", INT32, g->n, 0, &p) < 0) {
        PyBuffer_Release(&w); PyBuffer_Release(&d); return NULL;
    }
    Yen y = {g, w.buf, d.buf, p.buf, (int32_t)target, 0, {0, 0.0, 0}, 0};
    int rc = check_pred(g, p.buf, "pred_t");
    g->arena.size = g->accepted.size = g->costs.size = 0;
    if (rc == 0 && source == target) rc = single_path(g, (int32_t)source);
    else if (rc == 0 && y.d_t[source] < REACH) rc = yen(&y, k, (int32_t)source);  /* else none */
    PyBuffer_Release(&w); PyBuffer_Release(&d); PyBuffer_Release(&p);
    return rc < 0 ? NULL : paths_result(g);
}

/* (nodes, sizes): for each end, the tree path root -> end by `pred`, end to end as int64 bytes */
static PyObject *py_trace_paths(PyObject *self, PyObject *args) {
    PyObject *cap, *p_obj, *e_obj;
    Py_ssize_t root;
    if (!PyArg_ParseTuple(args, "OOOn:trace_paths", &cap, &p_obj, &e_obj, &root)) return NULL;
    Grid *g = grid_of(cap);
    if (!g || node_arg(root, g->n, "root") < 0) return NULL;
    Py_buffer p, e;
    if (get_array(p_obj, "pred", INT32, g->n, 0, &p) < 0) return NULL;
    if (get_array(e_obj, "ends", INT64, -1, 0, &e) < 0) { PyBuffer_Release(&p); return NULL; }
    const int32_t *pred = p.buf;
    const int64_t *ends = e.buf;
    Py_ssize_t n_ends = e.len / 8, total = 0;
    PyObject *sizes = NULL, *nodes = NULL;
    if (check_pred(g, pred, "pred") < 0 || !(sizes = PyList_New(n_ends))) goto done;
    for (Py_ssize_t i = 0; i < n_ends; i++) {
        int64_t v = ends[i];
        Py_ssize_t len = 1;
        if (v < 0 || v >= g->n) { PyErr_SetString(PyExc_ValueError, "ends must be node indices");
                                  goto fail; }
        for (; v != root; v = pred[v], len++) {
            if (v < 0 || len > g->n) {
                PyErr_SetString(PyExc_ValueError, "pred does not lead every end to the root");
                goto fail;
            }
        }
        PyObject *size = PyLong_FromSsize_t(len);
        if (!size) goto fail;
        PyList_SET_ITEM(sizes, i, size);
        total += len;
    }
    nodes = PyBytes_FromStringAndSize(NULL, total * (Py_ssize_t)sizeof(int64_t));
    if (!nodes) goto fail;
    int64_t *out = (int64_t *)PyBytes_AS_STRING(nodes);
    for (Py_ssize_t i = 0; i < n_ends; i++) {
        Py_ssize_t len = PyLong_AsSsize_t(PyList_GET_ITEM(sizes, i));
        int64_t v = ends[i];
        for (Py_ssize_t t = len - 1; t >= 0; t--, v = pred[v]) out[t] = v;
        out += len;
    }
    PyBuffer_Release(&p); PyBuffer_Release(&e);
    return Py_BuildValue("(NN)", nodes, sizes);
fail:
    Py_CLEAR(sizes);
done:
    PyBuffer_Release(&p); PyBuffer_Release(&e);
    return NULL;
}

/* ---- plan relaxation ----------------------------------------------------------------------- */

/* relax.relax_plan's iterations as its numpy expressions compute them, operation by operation:
 * FieldGrid.sample's bilinear weights and sums in their association order, the push where F is
 * below the threshold, and the smoothing of every inner waypoint from the old values of all. */

typedef struct {
    const double *f, *fx, *fy;   /* the blurred field and its gradient (rows, cols); f NULL: none */
    double x_min, y_min, dx, dy, push, threshold;
    Py_ssize_t rows, cols;
} Relax;

/* np.minimum(np.maximum(x, lo), hi): NaN passes through both, as in numpy */
static inline double clamp_as_numpy(double x, double lo, double hi) {
    x = (x >= lo || isnan(x)) ? x : lo;
    return (x <= hi || isnan(x)) ? x : hi;
}

/* np.floor(x).astype(np.int64) clamped to [0, hi], x in [0, hi + 1] or NaN: numpy casts NaN to
 * INT64_MIN on x86 (0 on arm), which the clamp turns into 0 either way */
static inline Py_ssize_t lower_cell(double x, Py_ssize_t hi) {
    if (isnan(x)) return 0;
    Py_ssize_t i = (Py_ssize_t)floor(x);
    return i < 0 ? 0 : (i > hi ? hi : i);
}

/* FieldGrid.sample of the three layers at p, then the push: p += (push * (F < threshold)) * dF */
static void push_waypoint(const Relax *r, double *p) {
    double fr = clamp_as_numpy((p[0] - r->x_min) / r->dx - 0.5, 0.0, (double)(r->rows - 1));
    double fc = clamp_as_numpy((p[1] - r->y_min) / r->dy - 0.5, 0.0, (double)(r->cols - 1));
    Py_ssize_t r0 = lower_cell(fr, r->rows - 2), c0 = lower_cell(fc, r->cols - 2);
    double ar = fr - (double)r0, ac = fc - (double)c0;
    double w00 = (1.0 - ar) * (1.0 - ac), w01 = (1.0 - ar) * ac;
    double w10 = ar * (1.0 - ac), w11 = ar * ac;
    Py_ssize_t i = r0 * r->cols + c0, j = i + r->cols;
#define BILINEAR(v) (((w00 * (v)[i] + w01 * (v)[i + 1]) + w10 * (v)[j]) + w11 * (v)[j + 1])
    double step = r->push * (double)(BILINEAR(r->f) < r->threshold);
    double gx = BILINEAR(r->fx), gy = BILINEAR(r->fy);
#undef BILINEAR
    /* added even where step is 0: 0 * dF may be -0 or NaN, and numpy adds it */
    p[0] += step * gx;
    p[1] += step * gy;
}

/* full[1:-1] += smoothing * (full[:-2] - 2.0 * full[1:-1] + full[2:]) on n points (n, 2) */
static void smooth_waypoints(double *full, Py_ssize_t n, double smoothing) {
    for (int d = 0; d < 2; d++) {
        double before = full[d];  /* the old value of the previous point */
        for (Py_ssize_t k = 1; k + 1 < n; k++) {
            double here = full[2 * k + d];
            full[2 * k + d] = here + smoothing * ((before - 2.0 * here) + full[2 * (k + 1) + d]);
            before = here;
        }
    }
}

static void relax_run(const Relax *r, double *full, Py_ssize_t n, Py_ssize_t iterations,
                      double smoothing) {
    for (Py_ssize_t it = 0; it < iterations; it++) {
        if (r->f)
            for (Py_ssize_t k = 1; k < n; k++) push_waypoint(r, full + 2 * k);
        smooth_waypoints(full, n, smoothing);
    }
}

/* The grid's constants, checked: every index the sampling forms lies inside the layers. */
static int relax_grid(Relax *r, PyObject *grid) {
    if (!PyArg_ParseTuple(grid, "ddddnn;grid must be (x_min, y_min, dx, dy, rows, cols)",
                          &r->x_min, &r->y_min, &r->dx, &r->dy, &r->rows, &r->cols))
        return -1;
    if (r->rows < 2 || r->cols < 2 || r->rows > PY_SSIZE_T_MAX / 8 / r->cols) {
        PyErr_Format(PyExc_ValueError, "grid must have rows, cols >= 2, got %zd x %zd",
                     r->rows, r->cols);
        return -1;
    }
    return 0;
}

static PyObject *py_relax(PyObject *self, PyObject *args) {
    PyObject *pts_obj, *layer_obj[3], *grid;
    Py_ssize_t iterations;
    double smoothing;
    Relax r = {NULL, NULL, NULL, 0, 0, 0, 0, 0, 0, 0, 0};
    if (!PyArg_ParseTuple(args, "OndOOOO!dd:relax", &pts_obj, &iterations, &smoothing,
                          &layer_obj[0], &layer_obj[1], &layer_obj[2], &PyTuple_Type, &grid,
                          &r.push, &r.threshold))
        return NULL;
    if (iterations < 0)
        return PyErr_Format(PyExc_ValueError, "iterations must be >= 0, got %zd", iterations);
    if (relax_grid(&r, grid) < 0) return NULL;
    int pushing = layer_obj[0] != Py_None;
    if ((layer_obj[1] != Py_None) != pushing || (layer_obj[2] != Py_None) != pushing) {
        PyErr_SetString(PyExc_ValueError, "field, grad_x and grad_y must all be arrays or all None");
        return NULL;
    }
    static const char *names[3] = {"field", "grad_x", "grad_y"};
    Py_buffer pts, layer[3];
    int held = 0, rc = -1;
    if (get_array(pts_obj, "points", FLOAT64, -1, 1, &pts) < 0) return NULL;
    Py_ssize_t n = pts.len / 16;
    if (n < 1 || pts.len % 16) {
        PyErr_SetString(PyExc_ValueError, "points must have shape (n, 2) with n >= 1");
        goto done;
    }
    for (; pushing && held < 3; held++)
        if (get_array(layer_obj[held], names[held], FLOAT64, r.rows * r.cols, 0, &layer[held]) < 0)
            goto done;
    if (pushing) { r.f = layer[0].buf; r.fx = layer[1].buf; r.fy = layer[2].buf; }
    relax_run(&r, pts.buf, n, iterations, smoothing);
    rc = 0;
done:
    while (held > 0) PyBuffer_Release(&layer[--held]);
    PyBuffer_Release(&pts);
    if (rc < 0) return NULL;
    Py_RETURN_NONE;
}

/* visible(occupied, grid, origins, cos, sin, radii, seen): for each view v (origins (n, 2)) and
 * each of its rays (cos, sin (n, rays)), the points origin + direction * radius at every radius,
 * as visible_cells_reference forms them: a point inside the grid is seen until the ray's first
 * occupied cell, which is seen too; points outside neither count nor block. Sets seen's cells
 * to 1 (rows * cols uint8), leaving the others as they are. */
static PyObject *py_visible(PyObject *self, PyObject *args) {
    PyObject *occ_obj, *grid, *o_obj, *c_obj, *s_obj, *r_obj, *seen_obj;
    if (!PyArg_ParseTuple(args, "OO!OOOOO:visible", &occ_obj, &PyTuple_Type, &grid, &o_obj,
                          &c_obj, &s_obj, &r_obj, &seen_obj))
        return NULL;
    Relax g;
    if (relax_grid(&g, grid) < 0) return NULL;
    Py_buffer b[6];
    int held = 0, rc = -1;
    if (get_array(occ_obj, "occupied", UINT8, g.rows * g.cols, 0, &b[held]) < 0) goto done;
    held++;
    if (get_array(o_obj, "origins", FLOAT64, -1, 0, &b[held]) < 0) goto done;
    held++;
    Py_ssize_t n = b[1].len / 16;
    if (b[1].len % 16) {
        PyErr_SetString(PyExc_ValueError, "origins must have shape (n, 2)");
        goto done;
    }
    if (get_array(c_obj, "cos", FLOAT64, -1, 0, &b[held]) < 0) goto done;
    held++;
    if (get_array(s_obj, "sin", FLOAT64, b[2].len / 8, 0, &b[held]) < 0) goto done;
    held++;
    if (n == 0 ? b[2].len != 0 : (b[2].len / 8) % n) {
        PyErr_SetString(PyExc_ValueError, "cos and sin must have shape (n, rays)");
        goto done;
    }
    if (get_array(r_obj, "radii", FLOAT64, -1, 0, &b[held]) < 0) goto done;
    held++;
    if (get_array(seen_obj, "seen", UINT8, g.rows * g.cols, 1, &b[held]) < 0) goto done;
    held++;
    const uint8_t *occ = b[0].buf;
    const double *org = b[1].buf, *cs = b[2].buf, *sn = b[3].buf, *rad = b[4].buf;
    uint8_t *seen = b[5].buf;
    Py_ssize_t rays = n ? b[2].len / 8 / n : 0, m = b[4].len / 8;
    for (Py_ssize_t v = 0; v < n; v++) {
        double x = org[2 * v], y = org[2 * v + 1];
        for (Py_ssize_t k = 0; k < rays; k++) {
            double c = cs[v * rays + k], s = sn[v * rays + k];
            for (Py_ssize_t j = 0; j < m; j++) {
                /* numpy's order: the offset first, then the origin; fractional, then floor */
                double tx = c * rad[j], ty = s * rad[j];
                double px = x + tx, py = y + ty;
                double fr = floor(((px - g.x_min) / g.dx - 0.5) + 0.5);
                double fc = floor(((py - g.y_min) / g.dy - 0.5) + 0.5);
                if (!(fr >= 0 && fr < (double)g.rows && fc >= 0 && fc < (double)g.cols)) continue;
                Py_ssize_t cell = (Py_ssize_t)fr * g.cols + (Py_ssize_t)fc;
                seen[cell] = 1;
                if (occ[cell]) break;  /* the first occupied cell is seen and ends the ray */
            }
        }
    }
    rc = 0;
done:
    while (held > 0) PyBuffer_Release(&b[--held]);
    if (rc < 0) return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"visible", py_visible, METH_VARARGS,
     "visible(occupied, grid, origins, cos, sin, radii, seen): marks in seen (rows * cols uint8)\n"
     "the cells the rays see, as visibility.visible_cells_reference does."},
    {"grid", py_grid, METH_VARARGS,
     "grid(nbr) -> capsule: the checked (n, 8) int64 neighbour table and work buffers."},
    {"slot_weights", py_slot_weights, METH_VARARGS,
     "slot_weights(grid, cost, lengths, w_slot): fills w_slot (n, 8) float64 as\n"
     "GridGraph.slot_weights does: the mean of the two node costs times the slot's length."},
    {"dijkstra", py_dijkstra, METH_VARARGS,
     "dijkstra(grid, w_slot, source, limit, dist, pred): fills dist (n,) float64 and pred (n,)\n"
     "int32 (-9999 at the source and where unreached) as scipy's dijkstra on GridGraph.matrix."},
    {"k_shortest_paths", py_k_shortest_paths, METH_VARARGS,
     "k_shortest_paths(grid, w_slot, source, target, k, d_t, pred_t) -> (nodes, sizes, costs):\n"
     "Yen's paths as prior.k_shortest_paths_reference gives them, from the tree (d_t, pred_t)\n"
     "of a search from the target; nodes is int64 bytes, the paths end to end."},
    {"trace_paths", py_trace_paths, METH_VARARGS,
     "trace_paths(grid, pred, ends, root) -> (nodes, sizes): the paths root -> end by pred."},
    {"relax", py_relax, METH_VARARGS,
     "relax(points, iterations, smoothing, field, grad_x, grad_y, grid, push, threshold):\n"
     "relax.relax_plan's iterations on points (n, 2) float64 in place, the robot first; field\n"
     "and its gradient (rows, cols) float64 or all three None (smoothing only); grid is\n"
     "(x_min, y_min, dx, dy, rows, cols)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_gridpaths",
    "Compiled shortest paths on the grid graph of stepnav.planning.prior, and plan relaxation.",
    -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__gridpaths(void) { return PyModule_Create(&module); }
