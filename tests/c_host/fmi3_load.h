/*
 * fmi3_load.h: the FMI 3.0 functions of a C host, linked in or loaded.
 *
 * Define FUNCTIONS(X) (one X(name) per FMI 3.0 function the host calls) before including
 * it: it defines the struct Api of their pointers and load(api, path), which takes them
 * from the FMU's sources compiled into the host (FMI3_LINKED: the sanitizer build), from
 * a DLL with LoadLibrary (Windows, or wine), or from a shared library with dlopen.
 * Returns 0, or 1 with the reason printed.
 */
#ifndef FMI3_LOAD_H
#define FMI3_LOAD_H

#include <stdio.h>
#include <string.h>

#include "fmi3Functions.h"

typedef struct {
#define FIELD(name) name##TYPE *name;
    FUNCTIONS(FIELD)
#undef FIELD
} Api;

#if defined(FMI3_LINKED)
static int load(Api *api, const char *path) {
    (void)path;
#define TAKE(name) api->name = name;
    FUNCTIONS(TAKE)
#undef TAKE
    return 0;
}
#elif defined(_WIN32)
#include <windows.h>
static int load(Api *api, const char *path) {
    HMODULE h;
    SetErrorMode(SEM_FAILCRITICALERRORS | SEM_NOOPENFILEERRORBOX);
    h = LoadLibraryA(path);
    if (!h) {
        printf("cannot load %s (error %lu)\n", path, (unsigned long)GetLastError());
        return 1;
    }
#define TAKE(name) \
    if (!(api->name = (name##TYPE *)(void (*)(void))GetProcAddress(h, #name))) { \
        printf("%s has no %s\n", path, #name); return 1; }
    FUNCTIONS(TAKE)
#undef TAKE
    return 0;
}
#else
#include <dlfcn.h>
static int load(Api *api, const char *path) {
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) {
        printf("cannot load %s: %s\n", path, dlerror());
        return 1;
    }
#define TAKE(name) { \
        void *sym = dlsym(h, #name); \
        if (!sym) { printf("%s has no %s\n", path, #name); return 1; } \
        memcpy(&api->name, &sym, sizeof sym); }
    FUNCTIONS(TAKE)
#undef TAKE
    return 0;
}
#endif

#endif /* FMI3_LOAD_H */
