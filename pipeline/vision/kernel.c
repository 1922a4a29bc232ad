/* The per-pixel tests of the tracker's background models, fused: the illumination gain
   divided out, the interval (less its gap) tested, and a foreground pixel tested for a
   shadow, in one pass over the pixels a step reads. numpy and OpenCV do the same in one
   pass per operation, each with its own temporaries; on the few thousand pixels of a
   tracked frame their call overheads and the re-reads cost more than the tests. The
   results are the same as the numpy path's (pipeline.vision.illumination), bit for bit:
   the tests compare the two. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "kernel.h"

static inline int clampi(int v, int lo, int hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* The corrected value of the image pixel at p (3 bytes). */
static inline void correct(const uint8_t *p, const uint8_t *lut, uint8_t c[3]) {
    c[0] = lut[p[0]];
    c[1] = lut[256 + p[1]];
    c[2] = lut[512 + p[2]];
}

/* Whether any channel of c lies outside [lo, hi] (branch-free: a ball's pixels fail some
   channel, the table's pass all). */
static inline int outside(const uint8_t *lo, const uint8_t *hi, const uint8_t c[3]) {
    return (c[0] < lo[0]) | (c[0] > hi[0]) | (c[1] < lo[1]) | (c[1] > hi[1]) | (c[2] < lo[2]) |
           (c[2] > hi[2]);
}

/* Whether c lies in the cell's gap in some channel (a lamp's value between its states). */
static inline int in_gap(const vk_model *m, long cell, const uint8_t c[3]) {
    const uint8_t *lo = m->gap_lower + 3 * cell, *hi = m->gap_upper + 3 * cell;
    for (int k = 0; k < 3; k++)
        if (c[k] >= lo[k] && c[k] <= hi[k]) return 1;
    return 0;
}

/* Background: inside the interval in every channel (record r of the cell), in the gap in
   none. */
static inline int is_background(const vk_model *m, const uint8_t *r, long cell,
                                const uint8_t c[3]) {
    return !outside(r, r + 3, c) && !((r[6] & VK_GAP) && in_gap(m, cell, c));
}

/* 1 / max(r, 1) in float32 for every uint8 reference r (illumination.py's _RECIPROCAL). */
static float reciprocal[256];

void vk_init(void) {
    for (int r = 0; r < 256; r++) reciprocal[r] = 1.0f / (r > 1 ? (float)r : 1.0f);
}

/* Whether c is a background state (reference ref, bounds lo..hi) uniformly darkened: every
   channel within its shadow bounds, and the ratios of the well-lit channels within
   `spread` of each other. */
static inline int darkened(const vk_model *m, const uint8_t *ref, const uint8_t *lo,
                           const uint8_t *hi, const uint8_t c[3]) {
    if (outside(lo, hi, c)) return 0;
    float top = 0.0f, low = INFINITY;
    for (int k = 0; k < 3; k++) {
        if ((float)ref[k] < m->lit) continue;  /* a dark channel's ratio is noise */
        float q = (float)c[k] * reciprocal[ref[k]];
        top = q > top ? q : top;
        low = q < low ? q : low;
    }
    return top - low <= m->spread;
}

/* darkened() for a lit lamp's state: its reference is the unlit state plus the lamp's part
   times the frame's inverse gain (the lamp is its own light: dividing the GI gain out
   scales it), so its bounds are computed here, in float32 as illumination.lamp_darkened. */
static inline int lamp_darkened(const vk_model *m, const uint8_t *unlit, const uint8_t *lit,
                                const uint8_t c[3]) {
    float top = 0.0f, low = INFINITY;  /* no lit channel: -inf, a dark pixel darkened */
    for (int k = 0; k < 3; k++) {
        float e = (float)unlit[k] + (float)((int)lit[k] - (int)unlit[k]) * m->lamp_gain[k];
        float v = (float)c[k];
        if (e >= m->lit) {
            if (v < m->ratio_lo * e || v > m->ratio_hi * e) return 0;
            float q = v / e;
            top = q > top ? q : top;
            low = q < low ? q : low;
        } else if (v > e + m->dark_slack) {
            return 0;
        }
    }
    return top - low <= m->spread;
}

static inline int is_shadow(const vk_model *m, long cell, const uint8_t c[3]) {
    const uint8_t *r = m->rec + 16 * cell;
    if (darkened(m, r + 7, r + 10, r + 13, c)) return 1;
    if (!(r[6] & VK_SECOND)) return 0;
    return lamp_darkened(m, r + 7, m->ref2 + 3 * cell, c);
}

/* Asks for the cache lines of [p, p + n) ahead of their use: the rows of a crop are pages
   apart, which the hardware prefetcher does not follow. */
static inline void prefetch(const uint8_t *p, long n) {
    for (long k = 0; k < n; k += 64) __builtin_prefetch(p + k);
    __builtin_prefetch(p + n - 1);
}

/* The test of the h x w cells, written as value[0] for the background, value[1] for a
   shadow and value[2] for the foreground (counted). */
static const uint8_t LABELS[3] = {0, 127, 255};

static int run(const vk_model *m, const uint8_t *image, int ih, int iw, int x0, int y0, int s,
               int dx, int dy, int gx, int gy, int h, int w, const uint8_t *lut, int shadows,
               const uint8_t value[3], uint8_t *out) {
    enum { AHEAD = 2 };  /* rows */
    int count = 0;
    shadows = shadows && m->shadows;
    if (w <= 0) return 0;
    /* Local copies: the uint8_t stores below may alias anything, which would otherwise make
       the compiler reload every field after each. */
    const uint8_t *const rec = m->rec;
    const long mw = m->w;
    uint8_t lut0[256], lut1[256], lut2[256];
    memcpy(lut0, lut, 256), memcpy(lut1, lut + 256, 256), memcpy(lut2, lut + 512, 256);
    /* The columns read: clamped at the frame's edges (a shaken camera, a crop at the edge). */
    int xs[w];
    for (int j = 0; j < w; j++) xs[j] = 3 * clampi(x0 + j * s + dx, 0, iw - 1);
    for (int i = 0; i < h; i++) {
        if (i + AHEAD < h) {
            int ya = clampi(y0 + (i + AHEAD) * s + dy, 0, ih - 1);
            prefetch(image + (long)ya * iw * 3 + xs[0], xs[w - 1] - xs[0] + 3);
            prefetch(rec + 16 * ((gy + i + AHEAD) * mw + gx), 16L * w);
        }
        int y = clampi(y0 + i * s + dy, 0, ih - 1);
        const uint8_t *row = image + (long)y * iw * 3;
        long base = (gy + i) * mw + gx;
        const uint8_t *r = rec + 16 * base;
        uint8_t *o = out + (long)i * w;
        for (int j = 0; j < w; j++, r += 16) {
            const uint8_t *p = row + xs[j];
            uint8_t c[3] = {lut0[p[0]], lut1[p[1]], lut2[p[2]]};
            int bg = !outside(r, r + 3, c);  /* (is_background, inlined by hand: hot) */
            if (bg && (r[6] & VK_GAP)) bg = !in_gap(m, base + j, c);
            if (bg)
                o[j] = value[0];
            else if (shadows && is_shadow(m, base + j, c))
                o[j] = value[1];
            else
                o[j] = value[2], count++;
        }
    }
    return count;
}

int vk_foreground(const vk_model *m, const uint8_t *image, int ih, int iw, int x0, int y0,
                  int s, int dx, int dy, int gx, int gy, int h, int w, const uint8_t *lut,
                  int shadows, uint8_t *out) {
    return run(m, image, ih, iw, x0, y0, s, dx, dy, gx, gy, h, w, lut, shadows, LABELS, out);
}

/* dst (h x w, 0 / 1) = 1 where at least `vote` of the 3x3 cells of src (0 / 1) around are
   1; outside src repeats its edge (edge: OpenCV's median border) or is 0. Column sums of
   three rows, then sums of three of those. Returns 0, or -1 out of memory. */
static int vote3(const uint8_t *src, int h, int w, int vote, int edge, uint8_t *dst) {
    if (h <= 0 || w <= 0) return 0;
    int pw = w + 2;
    uint16_t *col = malloc(sizeof(uint16_t) * pw);
    if (!col) return -1;
    for (int i = 0; i < h; i++) {
        const uint8_t *b = src + (long)i * w;
        const uint8_t *a = i > 0 ? b - w : (edge ? b : NULL);
        const uint8_t *c = i + 1 < h ? b + w : (edge ? b : NULL);
        for (int j = 0; j < w; j++) col[j + 1] = b[j] + (a ? a[j] : 0) + (c ? c[j] : 0);
        col[0] = edge ? col[1] : 0, col[w + 1] = edge ? col[w] : 0;
        uint8_t *o = dst + (long)i * w;
        for (int j = 0; j < w; j++) o[j] = col[j] + col[j + 1] + col[j + 2] >= vote;
    }
    free(col);
    return 0;
}

/* out (0 / 1) &= each mask (full frame, width iw, read at the cells' pixels), then 0 / 1
   -> 0 / 255. Returns the number of 255s. */
static int finish(uint8_t *out, int h, int w, int x0, int y0, int s, int iw,
                  const uint8_t *const *masks, int nmasks) {
    int count = 0;
    for (int i = 0; i < h; i++) {
        uint8_t *o = out + (long)i * w;
        for (int k = 0; k < nmasks; k++) {
            const uint8_t *mrow = masks[k] + (long)(y0 + i * s) * iw + x0;
            for (int j = 0; j < w; j++) o[j] &= mrow[(long)j * s] != 0;
        }
        for (int j = 0; j < w; j++) count += o[j], o[j] = (uint8_t)-o[j];
    }
    return count;
}

int vk_binary(const vk_model *m, const uint8_t *image, int ih, int iw, int x0, int y0, int s,
              int dx, int dy, int gx, int gy, int h, int w, const uint8_t *lut, int shadows,
              int level, int vote, const uint8_t *const *masks, int nmasks, uint8_t *scratch,
              uint8_t *out) {
    if (h <= 0 || w <= 0) return 0;
    const uint8_t above[3] = {0 > level, 127 > level, 255 > level};
    uint8_t *ones = vote > 0 ? scratch : out;
    run(m, image, ih, iw, x0, y0, s, dx, dy, gx, gy, h, w, lut, shadows, above, ones);
    if (vote > 0 && vote3(ones, h, w, vote, vote == 5, out)) return -1;
    return finish(out, h, w, x0, y0, s, iw, masks, nmasks);
}

int vk_acquire(const vk_model *m, const uint8_t *image, int ih, int iw, int s,
               const uint8_t *lut, int shadows, int level, int vote,
               const uint8_t *const *masks, int nmasks, uint8_t *scratch, uint8_t *out) {
    int h = m->h, w = m->w;
    /* The interval test alone (0 / 1), then its 3x3 majority (sensor noise voted away)... */
    static const uint8_t ones[3] = {0, 0, 1};
    run(m, image, ih, iw, 0, 0, s, 0, 0, 0, 0, h, w, lut, 0, ones, scratch);
    if (vote3(scratch, h, w, 5, 1, out)) return -1;
    /* ...and only what is left tested for a shadow (step 2's level drops shadows, 127). */
    for (int i = 0; i < h; i++) {
        uint8_t *o = out + (long)i * w;
        const uint8_t *row = image + (long)(i * s < ih ? i * s : ih - 1) * iw * 3;
        for (int j = 0; j < w; j++) {
            if (!o[j]) continue;
            uint8_t c[3];
            correct(row + 3 * (j * s < iw ? j * s : iw - 1), lut, c);
            int label = shadows && m->shadows && is_shadow(m, (long)i * w + j, c) ? 127 : 255;
            o[j] = label > level;
        }
    }
    if (vote > 0) {
        if (vote3(out, h, w, vote, vote == 5, scratch)) return -1;
        memcpy(out, scratch, (size_t)h * w);
    }
    return finish(out, h, w, 0, 0, s, iw, masks, nmasks);
}

int vk_samples(const vk_model *m, const uint8_t *image, int ih, int iw, const int32_t *xs,
               const int32_t *ys, int n, int dx, int dy, const uint8_t *lut, uint8_t *out) {
    enum { AHEAD = 16 };  /* samples: a fresh frame's pixels are cache misses, overlapped */
    int count = 0;
    for (int k = 0; k < n; k++) {
        if (k + AHEAD < n) {
            int xa = clampi(xs[k + AHEAD] + dx, 0, iw - 1), ya = clampi(ys[k + AHEAD] + dy, 0, ih - 1);
            __builtin_prefetch(image + ((long)ya * iw + xa) * 3);
        }
        int x = clampi(xs[k] + dx, 0, iw - 1), y = clampi(ys[k] + dy, 0, ih - 1);
        uint8_t c[3];
        correct(image + ((long)y * iw + x) * 3, lut, c);
        int fg = !is_background(m, m->rec + 16L * k, k, c);
        out[k] = fg ? 255 : 0;
        count += fg;
    }
    return count;
}

/* k-th smallest of a[0..n) (Hoare's selection; a is reordered). */
static float select_kth(float *a, int n, int k) {
    int lo = 0, hi = n - 1;
    while (lo < hi) {
        float pivot = a[(lo + hi) / 2];
        int i = lo, j = hi;
        while (i <= j) {
            while (a[i] < pivot) i++;
            while (a[j] > pivot) j--;
            if (i <= j) {
                float t = a[i];
                a[i] = a[j], a[j] = t;
                i++, j--;
            }
        }
        if (k <= j)
            hi = j;
        else if (k >= i)
            lo = i;
        else
            break;
    }
    return a[k];
}

void vk_gain(const uint8_t *image, const int64_t *pixels, int n, const float *ref,
             float *gain, float *scratch, uint8_t *lut) {
    for (int k = 0; k < n; k++) __builtin_prefetch(image + 3 * pixels[k]);
    for (int c = 0; c < 3; c++) {
        for (int k = 0; k < n; k++) scratch[k] = (float)image[3 * pixels[k] + c] / ref[3 * k + c];
        gain[c] = select_kth(scratch, n, n / 2);
    }
    if (!lut) return;
    for (int c = 0; c < 3; c++) {
        float inv = 1.0f / (gain[c] > 1e-3f ? gain[c] : 1e-3f);
        for (int v = 0; v < 256; v++) {
            float x = rintf((float)v * inv);
            lut[256 * c + v] = x >= 255.0f ? 255 : (uint8_t)x;
        }
        lut[256 * c + 255] = 255;  /* clipped by the sensor: stays clipped (undo_gain) */
    }
}

double vk_edge_cost(const uint8_t *image, int iw, const int64_t *xs, const int64_t *ys,
                    int n, int dx, int dy, const float *inv, const float *ref) {
    double sum = 0.0;
    for (int k = 0; k < n; k++) __builtin_prefetch(image + ((ys[k] + dy) * (long)iw + xs[k] + dx) * 3);
    for (int k = 0; k < n; k++) {
        const uint8_t *p = image + ((ys[k] + dy) * (long)iw + xs[k] + dx) * 3;
        float g = ((float)p[0] * inv[0] + (float)p[1] * inv[1] + (float)p[2] * inv[2]) / 3.0f;
        sum += fabsf(g - ref[k]);
    }
    return n ? sum / n : 0.0;
}

int vk_refine_centroid(const uint8_t *mask, int h, int w, int pitch, double u, double v,
                       double radius, int iterations, double *uv) {
    /* The foreground pixels once, relative to the start; then each step is over those. */
    double *pts = malloc(sizeof(double) * 2 * ((size_t)h * w + 1));
    if (!pts) return -1;
    int np = 0;
    for (int i = 0; i < h; i++) {
        const uint8_t *row = mask + (long)i * pitch;
        for (int j = 0; j < w; j++)
            if (row[j]) pts[2 * np] = j - u, pts[2 * np + 1] = i - v, np++;
    }
    double du = 0.0, dv = 0.0, r2 = (radius * 1.05) * (radius * 1.05);
    int n = 0;
    for (int it = 0; it < iterations && np; it++) {
        double su = 0.0, sv = 0.0;
        int count = 0;
        for (int k = 0; k < np; k++) {
            double qu = pts[2 * k] - du, qv = pts[2 * k + 1] - dv;
            if (qu * qu + qv * qv <= r2) su += pts[2 * k], sv += pts[2 * k + 1], count++;
        }
        if (!count) break;
        n = count;
        double nu = su / count, nv = sv / count;
        int done = fabs(nu - du) + fabs(nv - dv) < 0.01;
        du = nu, dv = nv;
        if (done) break;
    }
    free(pts);
    uv[0] = u + du, uv[1] = v + dv;
    return n;
}

/* Solves the 3x3 system a x = b in place (Gaussian elimination, partial pivoting); 0 when
   singular. */
static int solve3(double a[3][3], double b[3], double x[3]) {
    for (int c = 0; c < 3; c++) {
        int p = c;
        for (int r = c + 1; r < 3; r++)
            if (fabs(a[r][c]) > fabs(a[p][c])) p = r;
        if (a[p][c] == 0.0) return 0;
        if (p != c) {
            for (int k = 0; k < 3; k++) {
                double t = a[c][k];
                a[c][k] = a[p][k], a[p][k] = t;
            }
            double t = b[c];
            b[c] = b[p], b[p] = t;
        }
        for (int r = c + 1; r < 3; r++) {
            double f = a[r][c] / a[c][c];
            for (int k = c; k < 3; k++) a[r][k] -= f * a[c][k];
            b[r] -= f * b[c];
        }
    }
    for (int r = 2; r >= 0; r--) {
        double s = b[r];
        for (int k = r + 1; k < 3; k++) s -= a[r][k] * x[k];
        x[r] = s / a[r][r];
    }
    return 1;
}

int vk_fit_circle(const int32_t *xy, int n, double cu, double cv, double radius, double tol,
                  int iterations, uint8_t *keep, uint8_t *fresh, double *out) {
    if (n < 8) return -1;
    double ou = 0.0, ov = 0.0, r = radius;
    int support = 0;
    for (int it = 0; it < iterations; it++) {
        /* Wide first, to reach the circle from a start pixels off; then tight. */
        double band = it < 2 ? tol : (0.5 * tol > 1.0 ? 0.5 * tol : 1.0);
        int count = 0, same = 1;
        for (int k = 0; k < n; k++) {
            double x = xy[2 * k] - cu - ou, y = xy[2 * k + 1] - cv - ov;
            fresh[k] = fabs(sqrt(x * x + y * y) - r) <= band;
            count += fresh[k];
            same &= it > 0 && fresh[k] == keep[k];
        }
        if (count < 8) return -1;
        if (it > 2 && same) break;
        double a[3][3] = {{0}}, b[3] = {0}, sol[3];
        for (int k = 0; k < n; k++) {
            keep[k] = fresh[k];
            if (!keep[k]) continue;
            double x = xy[2 * k] - cu, y = xy[2 * k + 1] - cv, z = x * x + y * y;
            double row[3] = {x, y, 1.0};
            for (int p = 0; p < 3; p++) {
                for (int q = 0; q < 3; q++) a[p][q] += row[p] * row[q];
                b[p] += row[p] * z;
            }
        }
        if (!solve3(a, b, sol)) return -1;
        ou = 0.5 * sol[0], ov = 0.5 * sol[1];
        double r2 = sol[2] + ou * ou + ov * ov;
        r = sqrt(r2 > 0.0 ? r2 : 0.0);
        support = count;
    }
    out[0] = cu + ou, out[1] = cv + ov, out[2] = r;
    return support;
}
