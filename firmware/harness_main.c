/*
 * quadgen generic firmware harness main(): in.bin -> qg_harness_call() -> out.bin (see harness.h).
 *
 * Exit status: QG_EXIT_OK, QG_EXIT_IO or QG_EXIT_BAD_HEADER (semihost.h).
 */
#include <stdint.h>
#include <stdio.h>

#include "harness.h"
#include "semihost.h"

#define QG_CACHE_VECTORS 8u /* first input vectors kept for the instruction-count loop */

static float qg_cache[QG_CACHE_VECTORS][QG_HARNESS_MAX_IO];
static float qg_in[QG_HARNESS_MAX_IO];
static float qg_out[QG_HARNESS_MAX_IO];

static int qg_run(FILE *fin, FILE *fout, uint32_t *n_cached, uint32_t *reps)
{
    uint32_t header[6];
    uint32_t out_header[4];
    uint32_t v;
    uint32_t i;

    if (fread(header, sizeof header[0], 6u, fin) != 6u) {
        return QG_EXIT_IO;
    }
    if (header[0] != QG_HARNESS_MAGIC_IN || header[1] != QG_HARNESS_VERSION ||
        header[2] != qg_harness.n_in || header[3] != qg_harness.n_out ||
        qg_harness.n_in > QG_HARNESS_MAX_IO || qg_harness.n_out > QG_HARNESS_MAX_IO) {
        return QG_EXIT_BAD_HEADER;
    }
    *reps = header[5];
    out_header[0] = QG_HARNESS_MAGIC_OUT;
    out_header[1] = QG_HARNESS_VERSION;
    out_header[2] = qg_harness.n_out;
    out_header[3] = header[4];
    if (fwrite(out_header, sizeof out_header[0], 4u, fout) != 4u) {
        return QG_EXIT_IO;
    }
    for (v = 0u; v < header[4]; ++v) {
        int32_t status;
        if (fread(qg_in, sizeof qg_in[0], qg_harness.n_in, fin) != qg_harness.n_in) {
            return QG_EXIT_IO;
        }
        if (v < QG_CACHE_VECTORS) {
            for (i = 0u; i < qg_harness.n_in; ++i) {
                qg_cache[v][i] = qg_in[i];
            }
            *n_cached = v + 1u;
        }
        status = qg_harness_call(qg_in, qg_out);
        if (fwrite(qg_out, sizeof qg_out[0], qg_harness.n_out, fout) != qg_harness.n_out ||
            fwrite(&status, sizeof status, 1u, fout) != 1u) {
            return QG_EXIT_IO;
        }
    }
    return QG_EXIT_OK;
}

int main(void)
{
    FILE *fin = fopen("in.bin", "rb");
    FILE *fout = fopen("out.bin", "wb");
    uint32_t n_cached = 0u;
    uint32_t reps = 0u;
    uint32_t r;
    int rc;

    if (fin == NULL || fout == NULL) {
        return QG_EXIT_IO;
    }
    rc = qg_run(fin, fout, &n_cached, &reps);
    if (fclose(fout) != 0 || fclose(fin) != 0) {
        rc = QG_EXIT_IO;
    }
    if (rc != QG_EXIT_OK) {
        return rc;
    }
    /* Instruction-count loop: the host runs the image with reps = 0 and reps = R and divides the
     * difference in executed instructions by R. */
    for (r = 0u; r < reps && n_cached > 0u; ++r) {
        (void)qg_harness_call(qg_cache[r % n_cached], qg_out);
    }
    return QG_EXIT_OK;
}
