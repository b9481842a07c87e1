/* dieselgov fuzz target without libFuzzer: runs LLVMFuzzerTestOneInput once on each file given
 * (a directory: each file in it, in name order). For the coverage build (replaying the corpus
 * with -fprofile-instr-generate) and for looking at one input in a plain debug build. */
#define _DEFAULT_SOURCE
#include <dirent.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static unsigned long replayed;

static int run_file(const char *path)
{
    FILE *f = fopen(path, "rb");
    uint8_t *buf;
    long n;
    if (f == NULL) {
        perror(path);
        return 1;
    }
    if ((fseek(f, 0L, SEEK_END) != 0) || ((n = ftell(f)) < 0L) || (fseek(f, 0L, SEEK_SET) != 0)) {
        perror(path);
        (void)fclose(f);
        return 1;
    }
    buf = (uint8_t *)malloc((size_t)n + 1U);
    if ((buf == NULL) || (fread(buf, 1U, (size_t)n, f) != (size_t)n)) {
        perror(path);
        free(buf);
        (void)fclose(f);
        return 1;
    }
    (void)fclose(f);
    (void)LLVMFuzzerTestOneInput(buf, (size_t)n);
    free(buf);
    replayed++;
    return 0;
}

static int run_path(const char *path)
{
    struct stat st;
    struct dirent **names;
    int n;
    int i;
    int rc = 0;
    if (stat(path, &st) != 0) {
        perror(path);
        return 1;
    }
    if (!S_ISDIR(st.st_mode)) {
        return run_file(path);
    }
    n = scandir(path, &names, NULL, alphasort);
    if (n < 0) {
        perror(path);
        return 1;
    }
    for (i = 0; i < n; i++) {
        if (names[i]->d_name[0] != '.') {
            char full[4096];
            (void)snprintf(full, sizeof(full), "%s/%s", path, names[i]->d_name);
            rc |= run_file(full);
        }
        free(names[i]);
    }
    free(names);
    return rc;
}

int main(int argc, char **argv)
{
    int rc = 0;
    int i;
    (void)LLVMFuzzerInitialize(&argc, &argv);
    for (i = 1; i < argc; i++) {
        rc |= run_path(argv[i]);
    }
    (void)fprintf(stderr, "dg_replay: %lu inputs replayed\n", replayed);
    return rc;
}
