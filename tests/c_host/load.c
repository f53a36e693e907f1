/*
 * load LIBRARY...: dlopen each shared library with RTLD_NOW and report. Built without
 * -lm on purpose: a host program that does not bring libm into its process, so that
 * a library that uses libm but does not declare it (no DT_NEEDED libm) fails to load.
 * Exit status: 0 all loaded, 1 one failed (its dlerror on stdout).
 */
#include <dlfcn.h>
#include <stdio.h>

int main(int argc, char **argv) {
    for (int i = 1; i < argc; i++) {
        void *lib = dlopen(argv[i], RTLD_NOW | RTLD_LOCAL);
        if (!lib) {
            printf("dlopen: %s\n", dlerror());
            return 1;
        }
        dlclose(lib);
    }
    printf("loaded %d\n", argc - 1);
    return 0;
}
