/*
 * null_category SO_PATH GUID RESOURCE_URI: instantiate an unzipped FMU's binary once,
 * logging on, with a logger that, like OMSimulator's (src/OMSimulatorLib/Component.cpp
 * makes a std::string of the category), cannot take a NULL category: it says so on stderr
 * and aborts. pythonfmu 0.7.0 reports a refused instantiation with a NULL category.
 * Exit status: 0 instantiated (and freed), 1 load error, 5 fmi2Instantiate returned NULL,
 * SIGABRT a NULL category.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    if (category == NULL) {
        fprintf(stderr, "host: log message with a NULL category; aborting\n");
        abort();
    }
    fprintf(stderr, "[%s|%d|%s] %s\n", name, (int)status, category, message);
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: null_category SO_PATH GUID RESOURCE_URI\n");
        return 1;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 1;
    }
    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
    fmi2FreeInstanceTYPE *free_instance = (fmi2FreeInstanceTYPE *)dlsym(lib, "fmi2FreeInstance");
    if (!instantiate || !free_instance) {
        fprintf(stderr, "dlsym: %s\n", dlerror());
        return 1;
    }
    const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("x", fmi2CoSimulation, argv[2], argv[3], &callbacks,
                                  fmi2False, fmi2True);
    if (!c) {
        fprintf(stderr, "host: fmi2Instantiate returned NULL\n");
        return 5;
    }
    free_instance(c);
    return 0;
}
