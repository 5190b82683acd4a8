/* stereo: disparity of a rectified pair through libfdscs.
 *
 *   stereo LEFT.ppm RIGHT.ppm OUT.pfm [--threads N] [--precision exact|fast] [--runs N]
 *
 * Binary PPM (P6, 8-bit) in, PFM out (the bytes `fdscs run --pfm` writes).
 * Weights: $FDSCS_WEIGHTS, then the default location (see README).
 * --runs N times N calls and prints the per-frame minimum and median.
 *
 * Build: cc -O2 -Wall -Werror examples/c/stereo.c -Iinclude -Ltarget/release -lfdscs
 */
#define _POSIX_C_SOURCE 199309L
#include "fdscs.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct {
    unsigned char *rgb;
    uint32_t width, height;
} ppm;

/* Reads the next header number of a PPM, skipping whitespace and comments. */
static int ppm_number(FILE *f, unsigned long *value) {
    int c = fgetc(f);
    for (;;) {
        while (c == ' ' || c == '\t' || c == '\n' || c == '\r') c = fgetc(f);
        if (c != '#') break;
        while (c != '\n' && c != EOF) c = fgetc(f);
    }
    if (c < '0' || c > '9') return -1;
    *value = 0;
    while (c >= '0' && c <= '9') {
        if (*value > 100000000UL) return -1;
        *value = *value * 10 + (unsigned long)(c - '0');
        c = fgetc(f);
    }
    /* exactly one whitespace byte ends the header's last number */
    return (c == ' ' || c == '\t' || c == '\n' || c == '\r') ? 0 : -1;
}

/* 0 on success; on failure prints one error line naming the file. */
static int read_ppm(const char *path, ppm *img) {
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "error: %s: %s\n", path, strerror(errno));
        return -1;
    }
    unsigned long w = 0, h = 0, maxval = 0;
    if (fgetc(f) != 'P' || fgetc(f) != '6' || ppm_number(f, &w) || ppm_number(f, &h) ||
        ppm_number(f, &maxval) || maxval != 255 || w == 0 || h == 0 || w > 65535 || h > 65535) {
        fprintf(stderr, "error: %s: not a binary 8-bit PPM (P6, maxval 255)\n", path);
        fclose(f);
        return -1;
    }
    size_t n = (size_t)w * h * 3;
    img->rgb = malloc(n);
    if (!img->rgb || fread(img->rgb, 1, n, f) != n) {
        fprintf(stderr, "error: %s: truncated PPM (%lux%lu needs %zu bytes of pixels)\n", path, w, h, n);
        free(img->rgb);
        img->rgb = NULL;
        fclose(f);
        return -1;
    }
    fclose(f);
    img->width = (uint32_t)w;
    img->height = (uint32_t)h;
    return 0;
}

/* Middlebury PFM: "Pf", size, scale -1 (little endian), rows bottom to top. */
static int write_pfm(const char *path, const float *disp, uint32_t w, uint32_t h) {
    FILE *f = fopen(path, "wb");
    if (!f) {
        fprintf(stderr, "error: %s: %s\n", path, strerror(errno));
        return -1;
    }
    int ok = fprintf(f, "Pf\n%u %u\n-1\n", w, h) > 0;
    for (uint32_t y = h; ok && y-- > 0;) {
        /* x86 and ARM are little endian, as PFM's scale -1 says */
        ok = fwrite(disp + (size_t)y * w, sizeof(float), w, f) == w;
    }
    if (fclose(f) != 0) ok = 0;
    if (!ok) fprintf(stderr, "error: %s: write failed\n", path);
    return ok ? 0 : -1;
}

static double now_ms(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static int usage(void) {
    fprintf(stderr,
            "usage: stereo LEFT.ppm RIGHT.ppm OUT.pfm [--threads N] [--precision exact|fast] [--runs N]\n");
    return 2;
}

int main(int argc, char **argv) {
    if (argc < 4) return usage();
    fdscs_options options;
    fdscs_options_default(&options, sizeof options);
    long runs = 1;
    for (int i = 4; i < argc; i++) {
        if (i + 1 >= argc) return usage();
        char *end = NULL;
        if (strcmp(argv[i], "--threads") == 0) {
            long n = strtol(argv[++i], &end, 10);
            if (*end || n < 1 || n > 1024) {
                fprintf(stderr, "error: --threads takes 1 to 1024, not %s\n", argv[i]);
                return 2;
            }
            options.threads = (uint32_t)n;
        } else if (strcmp(argv[i], "--precision") == 0) {
            i++;
            if (strcmp(argv[i], "exact") == 0) {
                options.precision = FDSCS_PRECISION_EXACT;
            } else if (strcmp(argv[i], "fast") == 0) {
                options.precision = FDSCS_PRECISION_FAST;
            } else {
                fprintf(stderr, "error: --precision takes exact or fast, not %s\n", argv[i]);
                return 2;
            }
        } else if (strcmp(argv[i], "--runs") == 0) {
            runs = strtol(argv[++i], &end, 10);
            if (*end || runs < 1 || runs > 10000) {
                fprintf(stderr, "error: --runs takes 1 to 10000, not %s\n", argv[i]);
                return 2;
            }
        } else {
            return usage();
        }
    }

    ppm left = {0}, right = {0};
    float *disp = NULL;
    double *times = NULL;
    fdscs_engine *engine = NULL;
    int status = 1;
    if (read_ppm(argv[1], &left) || read_ppm(argv[2], &right)) goto done;

    if (fdscs_engine_create(NULL, &options, &engine) != FDSCS_OK) {
        fprintf(stderr, "error: %s\n", fdscs_last_error());
        goto done;
    }
    if (*fdscs_engine_notice(engine)) fprintf(stderr, "note: %s\n", fdscs_engine_notice(engine));

    const fdscs_image l = {left.rgb, left.width, left.height, (size_t)left.width * 3,
                           (size_t)left.width * left.height * 3};
    const fdscs_image r = {right.rgb, right.width, right.height, (size_t)right.width * 3,
                           (size_t)right.width * right.height * 3};
    size_t pixels = (size_t)left.width * left.height;
    disp = malloc(pixels * sizeof *disp);
    times = malloc((size_t)runs * sizeof *times);
    if (!disp || !times) {
        fprintf(stderr, "error: out of memory for a %ux%u disparity\n", left.width, left.height);
        goto done;
    }
    fdscs_outputs out;
    fdscs_outputs_default(&out, sizeof out);
    out.disparity = disp;
    out.disparity_stride = left.width;
    out.disparity_size = pixels;
    for (long i = 0; i < runs; i++) {
        double t0 = now_ms();
        if (fdscs_engine_infer(engine, &l, &r, &out) != FDSCS_OK) {
            fprintf(stderr, "error: %s\n", fdscs_last_error());
            goto done;
        }
        times[i] = now_ms() - t0;
    }
    if (runs > 1) {
        qsort(times, (size_t)runs, sizeof *times, cmp_double);
        fprintf(stderr, "%ld runs: min %.1f ms, median %.1f ms a frame\n", runs, times[0], times[runs / 2]);
    }
    if (write_pfm(argv[3], disp, left.width, left.height)) goto done;
    status = 0;

done:
    fdscs_engine_destroy(engine);
    free(left.rgb);
    free(right.rgb);
    free(disp);
    free(times);
    return status;
}
