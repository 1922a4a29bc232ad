/* Declarations shared by the vision kernel (kernel.c) and its cffi binding (_kernel_build.py).

   A background model is given per pixel of a grid (the full frame, or every s-th pixel of
   it): its interval as 8-byte records, the optional gap inside it, and the shadow bounds of
   up to two background states (a lamp off and on). Images are H x W x 3 uint8, C order. */
#include <stdint.h>

typedef struct {
    /* (h, w, 16) per pixel: lower[3], upper[3], flags, then the shadow bounds of the first
       background state: reference[3], lower[3], upper[3]. One record, so that a pixel's
       test reads one cache line (a fresh frame's crop is all cache misses). */
    const uint8_t *rec;
    const uint8_t *gap_lower;     /* (h, w, 3), or NULL: no pixel has a gap */
    const uint8_t *gap_upper;
    const uint8_t *ref2;          /* the second background state (a lamp lit), (h, w, 3), or
                                     NULL: no pixel has one */
    const float *lamp_gain;       /* [3]: the frame's inverse GI gain, by which a lit lamp's
                                     part (ref2 - the first state) is scaled; set per frame */
    int h, w;                     /* grid size */
    int shadows;                  /* whether the records hold shadow bounds */
    float spread;                 /* shadow test: the lit channels' ratios within this */
    float lit;                    /* shadow test: channels under this carry no ratio */
    float ratio_lo, ratio_hi;     /* shadow test: a lit channel's ratio within these */
    float dark_slack;             /* shadow test: a dark channel at most this brighter */
} vk_model;

/* Record flags. */
#define VK_GAP 1      /* the pixel has a gap in its background interval */
#define VK_SECOND 2   /* its second shadow state differs from the first */

/* Fills the kernel's tables; called once, when the module is imported. */
void vk_init(void);

/* Foreground of the h x w cells from grid cell (gx, gy) on: cell (i, j) is the model's
   (gy + i, gx + j) and the image's pixel (y0 + i s + dy, x0 + j s + dx), clamped to the
   image (edge pixels repeated), and looked up in lut (3 x 256: channel c's value v is
   lut[256 c + v], the frame's illumination gain divided out). 0 background, 255
   foreground, 127 shadow (with shadows).
   Returns the number of 255s. */
int vk_foreground(const vk_model *m, const uint8_t *image, int ih, int iw, int x0, int y0,
                  int s, int dx, int dy, int gx, int gy, int h, int w, const uint8_t *lut,
                  int shadows, uint8_t *out);

/* Steps 1-3 fused: vk_foreground's labels (into scratch, h x w), above `level` and, with
   vote > 0, `vote` of the 3x3 around too (the image's edge repeated when vote is 5, as
   OpenCV's median; else outside counts as 0), and nonzero in each of the nmasks full-frame
   masks (H x W of the image, read at the cells' pixels without the shift). 255 / 0 into
   out. Returns the number of 255s. */
int vk_binary(const vk_model *m, const uint8_t *image, int ih, int iw, int x0, int y0, int s,
              int dx, int dy, int gx, int gy, int h, int w, const uint8_t *lut, int shadows,
              int level, int vote, const uint8_t *const *masks, int nmasks, uint8_t *scratch,
              uint8_t *out);

/* Step 9b's whole-frame pass at stride s (this model's grid is the frame's every s-th
   pixel, without the shift): the interval test, its 3x3 majority (sensor noise voted away
   before the shadow test, as OpenCV's median), the shadow test of what is left, then as
   vk_binary from the level on. Returns the number of 255s in out (m->h x m->w). */
int vk_acquire(const vk_model *m, const uint8_t *image, int ih, int iw, int s,
               const uint8_t *lut, int shadows, int level, int vote,
               const uint8_t *const *masks, int nmasks, uint8_t *scratch, uint8_t *out);

/* Foreground (0 / 255, no shadows) of n listed pixels: the model's grid is (n, 1), pixel k
   read at (xs[k] + dx, ys[k] + dy), clamped. Returns the number of 255s. */
int vk_samples(const vk_model *m, const uint8_t *image, int ih, int iw, const int32_t *xs,
               const int32_t *ys, int n, int dx, int dy, const uint8_t *lut, uint8_t *out);

/* The frame's illumination gain per channel: the upper median over the n sample pixels
   (flat pixel indices) of value / ref (ref (n, 3) float32), as float32; with lut, also the
   corrected-value table of 1 / max(gain, 1e-3) (see vk_foreground). */
void vk_gain(const uint8_t *image, const int64_t *pixels, int n, const float *ref,
             float *gain, float *scratch, uint8_t *lut);

/* The mean absolute difference between the grey of the n pixels (xs[k] + dx, ys[k] + dy)
   of image (width iw), each channel times inv[c], and ref[k]: how well a shift of the
   camera by (dx, dy) explains the print's edges. */
double vk_edge_cost(const uint8_t *image, int iw, const int64_t *xs, const int64_t *ys,
                    int n, int dx, int dy, const float *inv, const float *ref);

/* Step 10's mean shift: the centroid of the nonzero pixels of the h x w mask (row pitch
   pitch) within radius of (u, v) (mask coordinates), re-centred up to iterations times.
   Writes the centre to uv; returns the last count of pixels inside (0: none). */
int vk_refine_centroid(const uint8_t *mask, int h, int w, int pitch, double u, double v,
                       double radius, int iterations, double *uv);

/* Step 10's circle fit through the outline points xy (n x 2 int32) within tol of it (see
   pipeline.vision.steps.fit_circle). Writes (u, v, r) to out; returns the number of
   points on the circle, or -1 where too few fit or the normal equations are singular. */
int vk_fit_circle(const int32_t *xy, int n, double cu, double cv, double radius, double tol,
                  int iterations, uint8_t *keep, uint8_t *fresh, double *out);
