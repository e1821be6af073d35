/* The logger of the test hosts in tests/native: what an FMU logs is one line on stderr,
 * "[category] name (status): message", which the tests pick by its category
 * ("[logStatusError] Sum (3): ...").  FMI 3.0 has no name argument: the hosts pass the
 * instance's name as its instanceEnvironment.  Included after fmi2Functions.h or
 * fmi3Functions.h, it defines logger for that API. */
#include <stdarg.h>
#include <stdio.h>

#ifdef fmi3Functions_h
static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    fprintf(stderr, "[%s] %s (%d): %s\n", category ? category : "", (const char *)env,
            (int)status, message ? message : "");
}
#else
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list ap;
    (void)env;
    fprintf(stderr, "[%s] %s (%d): ", category ? category : "", name ? name : "", (int)status);
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}
#endif
