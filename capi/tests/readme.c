/* The README's C lines in a program: `capi/tests/c_programs.rs` pastes the
 * README's ```c block where the marker line stands, so the lines a reader
 * copies are the lines that compile and run. Usage: readme L.ppm R.ppm OUT.f32
 * (the disparity as raw native-endian float32, rows top to bottom). */
#include <stdio.h>
#include <stdlib.h>

#include "fdscs.h"

static int readme_lines(const unsigned char *left, const unsigned char *right, size_t w, size_t h, float *disp) {
    /* README */
    return 0;
}

/* A binary 8-bit PPM (P6, maxval 255, no comments), or NULL. */
static unsigned char *read_ppm(const char *path, size_t *w, size_t *h) {
    FILE *f = fopen(path, "rb");
    unsigned char *rgb = NULL;
    if (f && fscanf(f, "P6 %zu %zu 255", w, h) == 2 && fgetc(f) != EOF) {
        rgb = malloc(3 * *w * *h);
        if (rgb && fread(rgb, 3, *w * *h, f) != *w * *h) {
            free(rgb);
            rgb = NULL;
        }
    }
    if (f) fclose(f);
    return rgb;
}

int main(int argc, char **argv) {
    size_t w = 0, h = 0, w2 = 0, h2 = 0;
    if (argc != 4) return 2;
    unsigned char *left = read_ppm(argv[1], &w, &h), *right = read_ppm(argv[2], &w2, &h2);
    float *disp = left && right && w == w2 && h == h2 ? calloc(w * h, sizeof *disp) : NULL;
    int status = 2;
    if (disp && readme_lines(left, right, w, h, disp) == 0) {
        FILE *f = fopen(argv[3], "wb");
        status = f && fwrite(disp, sizeof *disp, w * h, f) == w * h ? 0 : 2;
        if (f && fclose(f) != 0) status = 2;
    } else if (disp) {
        status = 1;
    }
    free(left);
    free(right);
    free(disp);
    return status;
}
