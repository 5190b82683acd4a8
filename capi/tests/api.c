/* The C interface's contract, checked from C: bad arguments are errors with a
 * message (never a crash), strided buffers give the packed result bit for bit,
 * destroyed handles are refused, a second thread on a busy engine is refused.
 *
 *   api LEFT.ppm RIGHT.ppm     (weights: $FDSCS_WEIGHTS)
 *
 * Prints one line per failed check and ends with "N passed, M failed".
 */
#define _POSIX_C_SOURCE 200112L /* setenv, and the clocks of 199309L */
#include "fdscs.h"

#include <pthread.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <math.h>
#include <string.h>
#include <time.h>

static int passed, failed;

#define CHECK(cond, ...)                                              \
    do {                                                              \
        if (cond) {                                                   \
            passed++;                                                 \
        } else {                                                      \
            failed++;                                                 \
            printf("FAILED line %d: %s: ", __LINE__, #cond);          \
            printf(__VA_ARGS__);                                      \
            printf(" (last error: %s)\n", fdscs_last_error());        \
        }                                                             \
    } while (0)

/* `status` is `expected` and the thread's message mentions `needle`. */
#define EXPECT(call, expected, needle)                                                        \
    do {                                                                                      \
        fdscs_status got_ = (call);                                                           \
        CHECK(got_ == (expected) && strstr(fdscs_last_error(), (needle)) != NULL,             \
              "%s returned %s, expected %s with \"%s\"", #call, fdscs_status_name(got_),       \
              fdscs_status_name(expected), (needle));                                         \
    } while (0)

static unsigned char *read_ppm(const char *path, uint32_t *w, uint32_t *h) {
    FILE *f = fopen(path, "rb");
    unsigned maxval = 0;
    if (!f || fscanf(f, "P6 %u %u %u", w, h, &maxval) != 3 || maxval != 255 || fgetc(f) == EOF) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(2);
    }
    size_t n = (size_t)*w * *h * 3;
    unsigned char *rgb = malloc(n);
    if (!rgb || fread(rgb, 1, n, f) != n) exit(2);
    fclose(f);
    return rgb;
}

/* A thread that runs `runs` frames on an engine, retrying a frame the other thread holds. */
struct job {
    fdscs_engine *engine;
    const fdscs_image *l, *r;
    const fdscs_outputs *o;
    int runs, ok, busy, other;
    volatile int done;
};

static void *run_job(void *arg) {
    struct job *j = arg;
    while (j->ok < j->runs && j->other == 0) {
        fdscs_status s = fdscs_engine_infer(j->engine, j->l, j->r, j->o);
        if (s == FDSCS_OK) j->ok++;
        else if (s == FDSCS_ERR_BUSY) j->busy++;
        else j->other = s;
    }
    j->done = 1;
    return NULL;
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: api LEFT.ppm RIGHT.ppm\n");
        return 2;
    }
    uint32_t w, h, w2, h2;
    unsigned char *left = read_ppm(argv[1], &w, &h);
    unsigned char *right = read_ppm(argv[2], &w2, &h2);
    size_t pixels = (size_t)w * h;

    /* Version and names. */
    CHECK(fdscs_abi_version() == FDSCS_ABI_VERSION, "abi %u", fdscs_abi_version());
    CHECK(strlen(fdscs_version()) > 0, "empty version");
    CHECK(strcmp(fdscs_status_name(FDSCS_ERR_BAD_IMAGE), "FDSCS_ERR_BAD_IMAGE") == 0, "status name");
    CHECK(strcmp(fdscs_status_name(FDSCS_ERR_INTERNAL), "FDSCS_ERR_INTERNAL") == 0, "status name");
    CHECK(strcmp(fdscs_status_name(-3), "unknown") == 0 && strcmp(fdscs_status_name(99), "unknown") == 0,
          "out-of-range status");

    /* Options: defaults, sizes, bad values. */
    fdscs_options opt;
    memset(&opt, 0xff, sizeof opt);
    CHECK(fdscs_options_default(&opt, sizeof opt) == FDSCS_OK && opt.struct_size == sizeof opt &&
              opt.threads == 0 && opt.precision == FDSCS_PRECISION_EXACT && opt.max_pixels == 0,
          "defaults");
    EXPECT(fdscs_options_default(NULL, sizeof opt), FDSCS_ERR_NULL, "NULL");
    EXPECT(fdscs_options_default(&opt, 2), FDSCS_ERR_INVALID_ARGUMENT, "too small");

    fdscs_engine *e = (fdscs_engine *)1;
    EXPECT(fdscs_engine_create(NULL, NULL, NULL), FDSCS_ERR_NULL, "NULL");
    EXPECT(fdscs_engine_create("/nonexistent/bn600k.npz", NULL, &e), FDSCS_ERR_WEIGHTS_NOT_FOUND,
           "/nonexistent/bn600k.npz");
    CHECK(e == NULL, "handle not cleared on failure");
    EXPECT(fdscs_engine_create(argv[1], NULL, &e), FDSCS_ERR_BAD_WEIGHTS, "archive");
    fdscs_options bad;
    fdscs_options_default(&bad, sizeof bad);
    bad.precision = 7;
    EXPECT(fdscs_engine_create(NULL, &bad, &e), FDSCS_ERR_INVALID_ARGUMENT, "precision is 7");
    fdscs_options_default(&bad, sizeof bad);
    bad.threads = 5000;
    EXPECT(fdscs_engine_create(NULL, &bad, &e), FDSCS_ERR_INVALID_ARGUMENT, "5000 threads");
    /* An unknown FDSCS_ISA fails creation as an invalid argument naming the variable. */
    setenv("FDSCS_ISA", "avx9", 1);
    bad.threads = 1;
    bad.precision = FDSCS_PRECISION_FAST;
    EXPECT(fdscs_engine_create(NULL, &bad, &e), FDSCS_ERR_INVALID_ARGUMENT, "FDSCS_ISA");
    CHECK(e == NULL, "handle not cleared on an FDSCS_ISA failure");
    unsetenv("FDSCS_ISA");
    bad.precision = FDSCS_PRECISION_EXACT;
    bad.threads = 1;
    bad.struct_size = 3;
    EXPECT(fdscs_engine_create(NULL, &bad, &e), FDSCS_ERR_INVALID_ARGUMENT, "struct_size is 3");
    /* A newer header's larger struct: accepted when its unknown tail is zero, refused otherwise. */
    struct {
        fdscs_options o;
        uint64_t future;
    } newer;
    memset(&newer, 0, sizeof newer);
    fdscs_options_default(&newer.o, sizeof newer.o);
    newer.o.struct_size = sizeof newer;
    newer.o.threads = 1;
    newer.future = 1;
    EXPECT(fdscs_engine_create(NULL, &newer.o, &e), FDSCS_ERR_UNSUPPORTED, "newer fdscs.h");

    /* An older header's shorter struct (threads and precision only): the rest keeps defaults. */
    fdscs_options older;
    fdscs_options_default(&older, sizeof older);
    older.threads = 2;
    older.struct_size = 12;
    fdscs_engine *engine = NULL;
    EXPECT(fdscs_engine_create(NULL, &older, &engine), FDSCS_OK, "");
    CHECK(engine != NULL, "no handle");
    CHECK(strcmp(fdscs_last_error(), "") == 0, "message after success");
    CHECK(strcmp(fdscs_engine_tier(engine), "fp32") == 0, "exact engine's tier: %s", fdscs_engine_tier(engine));

    /* Reference: packed buffers. */
    float *ref = malloc(pixels * sizeof *ref);
    fdscs_image l = {left, w, h, (size_t)w * 3, pixels * 3};
    fdscs_image r = {right, w2, h2, (size_t)w2 * 3, (size_t)w2 * h2 * 3};
    fdscs_outputs o;
    fdscs_outputs_default(&o, sizeof o);
    o.disparity = ref;
    o.disparity_stride = w;
    o.disparity_size = pixels;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &o), FDSCS_OK, "");

    /* Strided input (4 spare bytes a row) and output (3 spare floats a row). */
    size_t in_stride = (size_t)w * 3 + 4, out_stride = (size_t)w + 3;
    unsigned char *ls = calloc(in_stride * h, 1), *rs = calloc(in_stride * h, 1);
    float *disp = calloc(out_stride * h, sizeof *disp);
    for (uint32_t y = 0; y < h; y++) {
        memcpy(ls + y * in_stride, left + (size_t)y * w * 3, (size_t)w * 3);
        memcpy(rs + y * in_stride, right + (size_t)y * w * 3, (size_t)w * 3);
        for (size_t x = w; x < out_stride; x++) disp[y * out_stride + x] = -7.0f;
    }
    fdscs_image lstr = {ls, w, h, in_stride, in_stride * h};
    fdscs_image rstr = {rs, w, h, in_stride, in_stride * (h - 1) + (size_t)w * 3};
    fdscs_outputs ostr = o;
    ostr.disparity = disp;
    ostr.disparity_stride = out_stride;
    ostr.disparity_size = out_stride * (h - 1) + w;
    EXPECT(fdscs_engine_infer(engine, &lstr, &rstr, &ostr), FDSCS_OK, "");
    int same = 1, untouched = 1;
    for (uint32_t y = 0; y < h; y++) {
        same &= memcmp(disp + y * out_stride, ref + (size_t)y * w, (size_t)w * sizeof(float)) == 0;
        if (y + 1 < h)
            for (size_t x = w; x < out_stride; x++) untouched &= disp[y * out_stride + x] == -7.0f;
    }
    CHECK(same, "strided result differs from the packed one");
    CHECK(untouched, "the padding between output rows was written");

    /* The left-right check: +INFINITY where the views disagree, the plain values elsewhere. */
    float *checked = malloc(pixels * sizeof *checked);
    fdscs_outputs oc = o;
    oc.disparity = checked;
    oc.lr_check = 1;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &oc), FDSCS_OK, "");
    size_t invalid = 0;
    int kept = 1;
    for (size_t i = 0; i < pixels; i++) {
        if (isinf(checked[i]) && checked[i] > 0) invalid++;
        else kept &= memcmp(&checked[i], &ref[i], sizeof(float)) == 0;
    }
    /* A small pair: many pixels fail the check, some pass. */
    CHECK(invalid > 0 && invalid < pixels, "lr-check: %zu of %zu pixels invalid", invalid, pixels);
    CHECK(kept, "lr-check changed a valid pixel");
    oc.lr_threshold = -1.0f;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &oc), FDSCS_ERR_INVALID_ARGUMENT, "threshold");
    /* A disparity range within the network's 256 px changes nothing; a negative one is an error. */
    fdscs_outputs om = o;
    om.disparity = checked;
    om.max_disparity = 200.0f;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &om), FDSCS_OK, "");
    CHECK(memcmp(checked, ref, pixels * sizeof(float)) == 0, "max_disparity 200 changed the map");
    om.max_disparity = -3.0f;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &om), FDSCS_ERR_INVALID_ARGUMENT, "largest disparity");

    /* The confidence map: (0, 1] everywhere, the same packed or strided, the disparity unchanged. */
    float *conf = malloc(pixels * sizeof *conf), *conf_s = calloc(out_stride * h, sizeof *conf_s);
    fdscs_outputs ok = o;
    ok.disparity = checked;
    ok.confidence = conf;
    ok.confidence_stride = w;
    ok.confidence_size = pixels;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &ok), FDSCS_OK, "");
    int in_range = 1;
    for (size_t i = 0; i < pixels; i++) in_range &= conf[i] > 0.0f && conf[i] <= 1.0f;
    CHECK(in_range, "confidence outside (0, 1]");
    CHECK(memcmp(checked, ref, pixels * sizeof(float)) == 0, "the confidence map changed the disparity");
    for (uint32_t y = 0; y < h; y++)
        for (size_t x = w; x < out_stride; x++) conf_s[y * out_stride + x] = -7.0f;
    ok.confidence = conf_s;
    ok.confidence_stride = out_stride;
    ok.confidence_size = out_stride * (h - 1) + w;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &ok), FDSCS_OK, "");
    same = 1, untouched = 1;
    for (uint32_t y = 0; y < h; y++) {
        same &= memcmp(conf_s + y * out_stride, conf + (size_t)y * w, (size_t)w * sizeof(float)) == 0;
        if (y + 1 < h)
            for (size_t x = w; x < out_stride; x++) untouched &= conf_s[y * out_stride + x] == -7.0f;
    }
    CHECK(same, "strided confidence differs from the packed one");
    CHECK(untouched, "the padding between confidence rows was written");
    ok.confidence_size -= 1;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &ok), FDSCS_ERR_INVALID_ARGUMENT, "confidence buffer of");
    ok.confidence = checked;
    ok.confidence_stride = w;
    ok.confidence_size = pixels;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &ok), FDSCS_ERR_INVALID_ARGUMENT, "overlap");
    ok.confidence = conf;
    ok.confidence_size = pixels;
    ok.disparity = NULL;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &ok), FDSCS_ERR_NULL, "confidence needs");
    /* A caller compiled before the confidence fields: what lies past its struct is not read. */
    ok.disparity = checked;
    ok.confidence = (float *)8;
    ok.struct_size = (uint32_t)offsetof(fdscs_outputs, confidence);
    EXPECT(fdscs_engine_infer(engine, &l, &r, &ok), FDSCS_OK, "");
    free(conf);
    free(conf_s);
    free(checked);

    /* An output in an image's memory is refused before anything is read or written. */
    size_t image_bytes = pixels * 3, gap = (image_bytes + 63) / 64 * 64;
    unsigned char *block = malloc(gap + pixels * sizeof(float));
    memcpy(block, left, image_bytes);
    fdscs_image lb = {block, w, h, (size_t)w * 3, image_bytes}, rb = lb;
    rb.data = block + gap - image_bytes; /* a right image ending where the 64-byte room does */
    rb.size = image_bytes;
    fdscs_outputs oi = o;
    oi.disparity = (float *)(block + gap - 64); /* the last 64 bytes of the image's room */
    oi.disparity_size = pixels;
    EXPECT(fdscs_engine_infer(engine, &lb, &r, &oi), FDSCS_ERR_INVALID_ARGUMENT,
           "outputs->disparity overlaps the left image's data");
    CHECK(memcmp(block, left, image_bytes) == 0, "the left image was written");
    EXPECT(fdscs_engine_infer(engine, &l, &rb, &oi), FDSCS_ERR_INVALID_ARGUMENT,
           "outputs->disparity overlaps the right image's data");
    oi.disparity = ref;
    oi.confidence = (float *)block;
    oi.confidence_stride = w;
    oi.confidence_size = pixels;
    EXPECT(fdscs_engine_infer(engine, &lb, &r, &oi), FDSCS_ERR_INVALID_ARGUMENT,
           "outputs->confidence overlaps the left image's data");
    oi.confidence = NULL;
    oi.disparity = (float *)(block + gap); /* just past the image: apart */
    EXPECT(fdscs_engine_infer(engine, &lb, &r, &oi), FDSCS_OK, "");
    CHECK(memcmp(block + gap, ref, pixels * sizeof(float)) == 0, "beside its image, another result");
    free(block);

    /* Bad buffers and arguments. */
    EXPECT(fdscs_engine_infer(engine, NULL, &r, &o), FDSCS_ERR_NULL, "NULL");
    EXPECT(fdscs_engine_infer(engine, &l, &r, NULL), FDSCS_ERR_NULL, "NULL");
    EXPECT(fdscs_engine_infer(NULL, &l, &r, &o), FDSCS_ERR_NULL, "engine is NULL");
    fdscs_image t = l;
    t.data = NULL;
    EXPECT(fdscs_engine_infer(engine, &t, &r, &o), FDSCS_ERR_NULL, "left image: data is NULL");
    t = l;
    t.stride = 0;
    EXPECT(fdscs_engine_infer(engine, &t, &r, &o), FDSCS_ERR_INVALID_ARGUMENT, "stride 0");
    t = r;
    t.stride = (size_t)w * 3 - 1;
    EXPECT(fdscs_engine_infer(engine, &l, &t, &o), FDSCS_ERR_INVALID_ARGUMENT, "right image: stride");
    t = l;
    t.size = pixels * 3 - 1;
    EXPECT(fdscs_engine_infer(engine, &t, &r, &o), FDSCS_ERR_INVALID_ARGUMENT, "too small");
    t = l;
    t.height = h - 1;
    t.size = (size_t)w * 3 * (h - 1);
    EXPECT(fdscs_engine_infer(engine, &t, &r, &o), FDSCS_ERR_BAD_IMAGE, "one size");
    t = l;
    t.width = 0;
    EXPECT(fdscs_engine_infer(engine, &t, &r, &o), FDSCS_ERR_BAD_IMAGE, "left image is 0x");
    fdscs_image tiny_l = {left, 16, 16, (size_t)w * 3, pixels * 3}, tiny_r = tiny_l;
    tiny_r.data = right;
    EXPECT(fdscs_engine_infer(engine, &tiny_l, &tiny_r, &o), FDSCS_ERR_BAD_IMAGE, "at least 32");
    fdscs_outputs ob = o;
    ob.disparity_stride = w - 1;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &ob), FDSCS_ERR_INVALID_ARGUMENT, "disparity_stride");
    ob = o;
    ob.disparity_size = pixels - 1;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &ob), FDSCS_ERR_INVALID_ARGUMENT, "too small");
    ob = o;
    ob.struct_size = 0;
    EXPECT(fdscs_engine_infer(engine, &l, &r, &ob), FDSCS_ERR_INVALID_ARGUMENT, "struct_size is 0");
    fdscs_outputs none;
    fdscs_outputs_default(&none, sizeof none);
    EXPECT(fdscs_engine_infer(engine, &l, &r, &none), FDSCS_OK, "");

    /* The pixel limit: an engine limited below the pair refuses it. */
    fdscs_options small;
    fdscs_options_default(&small, sizeof small);
    small.threads = 1;
    small.max_pixels = pixels - 1;
    fdscs_engine *limited = NULL;
    EXPECT(fdscs_engine_create(NULL, &small, &limited), FDSCS_OK, "");
    EXPECT(fdscs_engine_infer(limited, &l, &r, &o), FDSCS_ERR_BAD_IMAGE, "over the limit");
    EXPECT(fdscs_engine_destroy(limited), FDSCS_OK, "");

    /* One engine, two threads: a call while the other runs is refused, never raced. */
    float *disp2 = malloc(pixels * sizeof *disp2), *disp3 = malloc(pixels * sizeof *disp3);
    fdscs_outputs o2 = o, o3 = o;
    o2.disparity = disp2;
    o3.disparity = disp3;
    struct job job = {engine, &l, &r, &o2, 20, 0, 0, 0, 0};
    pthread_t thread;
    pthread_create(&thread, NULL, run_job, &job);
    int busy = 0, other = 0;
    while (!job.done) {
        fdscs_status s = fdscs_engine_infer(engine, &l, &r, &o3);
        if (s == FDSCS_ERR_BUSY && strstr(fdscs_last_error(), "another thread") != NULL) busy++;
        else if (s != FDSCS_OK) other = s;
        struct timespec pause = {0, 500000};
        nanosleep(&pause, NULL);
    }
    pthread_join(thread, NULL);
    CHECK(busy + job.busy > 0, "a concurrent call on one engine was never refused");
    CHECK(job.ok == 20 && job.other == 0 && other == 0, "calls failed: %s, %s", fdscs_status_name(job.other),
          fdscs_status_name(other));
    CHECK(memcmp(disp2, ref, pixels * sizeof(float)) == 0, "threaded result differs");

    /* Released handles. */
    EXPECT(fdscs_engine_destroy(engine), FDSCS_OK, "");
    EXPECT(fdscs_engine_infer(engine, &l, &r, &o), FDSCS_ERR_INVALID_HANDLE, "not a live engine");
    EXPECT(fdscs_engine_destroy(engine), FDSCS_ERR_INVALID_HANDLE, "not a live engine");
    EXPECT(fdscs_engine_destroy(NULL), FDSCS_OK, "");
    EXPECT(fdscs_engine_infer((fdscs_engine *)12345, &l, &r, &o), FDSCS_ERR_INVALID_HANDLE, "never created");
    CHECK(strcmp(fdscs_engine_notice(engine), "") == 0, "notice of a destroyed engine");
    CHECK(strcmp(fdscs_engine_tier(engine), "") == 0, "tier of a destroyed engine");

    free(left);
    free(right);
    free(ref);
    free(ls);
    free(rs);
    free(disp);
    free(disp2);
    free(disp3);
    printf("%d passed, %d failed\n", passed, failed);
    return failed != 0;
}
