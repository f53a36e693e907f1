/*
 * fmu_util.c: the pure functions of the native FMI layer that the models use
 * too (declared in fmu_model.h): the integer-multiple rule of
 * table_model/timegrid.py, the time tolerance and the empty step of
 * fmu_support/fmi_states.py, Python's repr() of a float for messages, the check of one
 * value set to a variable (fmu_check_value), and the evaluator of the joint rules of fmu_support/rules.py. No
 * instance, no state; the one C implementation of each.
 */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_model.h"

#ifndef FMU_CONST_TIME_RTOL
#error "config.h must define FMU_CONST_TIME_RTOL (table_model.timegrid.TIME_RTOL)"
#endif

int fmu_whole_multiple(double a, double b, long long *k) {
    double ratio, r;
    if (!(isfinite(a) && isfinite(b) && b > 0.0 && a >= 0.0)) return 0;
    ratio = a / b;
    if (!isfinite(ratio)) return 0;              /* as whole_multiple: no whole multiple */
    r = nearbyint(ratio);                        /* round half to even, as Python's round */
    if (fabs(ratio - r) > FMU_CONST_TIME_RTOL * fmax(1.0, ratio)) return 0;
    if (k) *k = r < 9.2e18 ? (long long)r : LLONG_MAX;
    return 1;
}

double fmu_time_tolerance(double t) {
    return FMU_CONST_TIME_RTOL * fmax(1.0, fabs(t));   /* fmu_support/fmi_states.py */
}

int fmu_empty_step(double now, double end) {
    return fabs(end - now) <= fmu_time_tolerance(now);   /* fmi_states.empty_step */
}

void fmu_repr(double x, char *buf, size_t size) {
    char e[40], digits[20], out[64];
    int p, nd = 0, neg, exp10, k = 0;
    const char *c;
    if (size == 0) return;
    if (isnan(x)) { snprintf(buf, size, "nan"); return; }
    if (isinf(x)) { snprintf(buf, size, x > 0 ? "inf" : "-inf"); return; }
    if (x == 0.0) { snprintf(buf, size, signbit(x) ? "-0.0" : "0.0"); return; }
    /* the fewest significant digits that read back as x */
    for (p = 1; p <= 17; p++) {
        snprintf(e, sizeof e, "%.*e", p - 1, x);
        if (strtod(e, NULL) == x) break;
    }
    /* e = [-]d[.ddd]e(+|-)XX: the digits and the decimal exponent */
    neg = (e[0] == '-');
    for (c = e + neg; *c && *c != 'e'; c++)
        if (*c >= '0' && *c <= '9' && nd < (int)sizeof digits - 1) digits[nd++] = *c;
    digits[nd] = '\0';
    exp10 = atoi(c + 1);
    while (nd > 1 && digits[nd - 1] == '0') digits[--nd] = '\0';
    if (neg) out[k++] = '-';
    if (exp10 >= -4 && exp10 < 16) {            /* Python's repr: positional */
        if (exp10 < 0) {
            out[k++] = '0';
            out[k++] = '.';
            for (int i = 0; i < -exp10 - 1; i++) out[k++] = '0';
            for (int i = 0; i < nd; i++) out[k++] = digits[i];
        } else {
            for (int i = 0; i <= exp10; i++) out[k++] = i < nd ? digits[i] : '0';
            out[k++] = '.';
            if (nd > exp10 + 1)
                for (int i = exp10 + 1; i < nd; i++) out[k++] = digits[i];
            else
                out[k++] = '0';
        }
        out[k] = '\0';
    } else {                                     /* exponent, at least two digits */
        out[k++] = digits[0];
        if (nd > 1) {
            out[k++] = '.';
            for (int i = 1; i < nd; i++) out[k++] = digits[i];
        }
        out[k] = '\0';
        snprintf(out + k, sizeof out - (size_t)k, "e%c%02d", exp10 < 0 ? '-' : '+', abs(exp10));
    }
    snprintf(buf, size, "%s", out);
}

/* ---- the check of one value (fmu_support/variables.py Variable.coerce) ------------ */

/* " unit" for messages, empty for dimensionless (and for Integers and Booleans). */
static const char *unit_suffix(const FmuVariable *var, char *buf, size_t size) {
    if (!var->unit || strcmp(var->unit, "1") == 0) return "";
    snprintf(buf, size, " %s", var->unit);
    return buf;
}

/* The variable's generated check (fmu_support.variables.Check.__call__): NULL if x
 * passes it, else its text. */
static const char *check_problem(const FmuVariable *var, double x) {
    const FmuCheck *k = &var->check;
    int ok = 1;
    switch (k->kind) {
    case FMU_CHECK_NONE:
        return NULL;
    case FMU_CHECK_FINITE:
        ok = isfinite(x);
        break;
    case FMU_CHECK_RANGE:
        ok = isfinite(x) && (k->lo_open ? x > k->lo : x >= k->lo)
             && (k->hi_open ? x < k->hi : x <= k->hi);
        break;
    case FMU_CHECK_ONE_OF:
        ok = 0;
        if (var->type != FMU_BOOLEAN)           /* Python: a bool is never one of them */
            for (int i = 0; i < k->n_values && i < FMU_CHECK_MAX_VALUES; i++)
                if (x == k->values[i]) ok = 1;
        break;
    default:
        ok = 0;
        break;
    }
    return ok ? NULL : (k->text ? k->text : "is refused");
}

/* Check one value x for the variable var as fmi2Set* would (not the state or
 * causality): Variable.coerce of fmu_support/variables.py, the same order and the same words.
 * Returns 0, or 1 with why = "NAME = VALUE ... problem". The value is written out
 * only for a refusal: its shortest round-trip form takes up to 17 printf/strtod pairs,
 * which on every fmi2SetReal of a master's loop cost more than the step itself. */
int fmu_check_value(const FmuVariable *var, double x, char *why, size_t why_size) {
    char unit[40], repr[40];
    const char *problem = NULL;
    enum { PASSES, NOT_FINITE, BEYOND_BOUND, CHECK } kind = PASSES;
    if (var->type == FMU_REAL) {
        int lenient = var->allow_nonfinite && var->causality == FMU_INPUT;
        if (!lenient && !isfinite(x)) kind = NOT_FINITE;
        else if (!lenient && var->bound > 0 && fabs(x) > var->bound) kind = BEYOND_BOUND;
    }
    if (kind == PASSES) {
        problem = check_problem(var, x);
        if (!problem) return 0;
        kind = CHECK;
    }
    if (var->type == FMU_REAL)
        fmu_repr(x, repr, sizeof repr);
    else if (var->type == FMU_INTEGER)
        snprintf(repr, sizeof repr, "%.0f", x);
    else
        snprintf(repr, sizeof repr, "%s", x != 0 ? "True" : "False");
    {
        const char *u = unit_suffix(var, unit, sizeof unit);
        if (kind == NOT_FINITE)
            snprintf(why, why_size, "%s = %s is not finite", var->name, repr);
        else if (kind == BEYOND_BOUND)
            snprintf(why, why_size, "%s = %s%s is beyond its physical bound |%s| <= %g%s",
                     var->name, repr, u, var->name, var->bound, u);
        else
            snprintf(why, why_size, "%s = %s%s %s", var->name, repr, u, problem);
    }
    return 1;
}

/* ---- joint rules (fmu_support/rules.py: Expr, Rule, render) ---------------------- */

/* a / b as IEEE arithmetic gives it, also for b = 0 (rules._div), without dividing by 0. */
static double rule_div(double a, double b) {
    if (b != 0.0) return a / b;
    if (a == 0.0 || isnan(a)) return NAN;
    return copysign(HUGE_VAL, a) * copysign(1.0, b);
}

/* The value of a postfix expression (rules.Expr.__call__); NaN for a malformed one. */
static double rule_value(const FmuExpr *e, const double *v) {
    double stack[FMU_EXPR_MAX];
    int top = 0;
    if (e->n > FMU_EXPR_MAX) return NAN;
    for (int i = 0; i < e->n && e->terms[i].op != FMU_OP_END; i++) {
        const FmuTerm *t = &e->terms[i];
        if (t->op == FMU_OP_VAR || t->op == FMU_OP_CONST) {
            stack[top++] = t->op == FMU_OP_VAR ? v[t->vr] : t->value;
        } else if (t->op == FMU_OP_ROUND) {
            if (top < 1) return NAN;
            stack[top - 1] = nearbyint(stack[top - 1]);   /* half to even; inf, NaN kept */
        } else {
            double a, b;
            if (top < 2) return NAN;
            b = stack[--top];
            a = stack[top - 1];
            stack[top - 1] = t->op == FMU_OP_ADD ? a + b : t->op == FMU_OP_SUB ? a - b
                           : t->op == FMU_OP_MUL ? a * b : rule_div(a, b);
        }
    }
    return top == 1 ? stack[0] : NAN;
}

static int rule_holds(const FmuRule *r, const double *v) {
    double a = rule_value(&r->a, v), b = rule_value(&r->b, v);
    switch (r->kind) {
    case FMU_RULE_WHOLE_MULTIPLE: return fmu_whole_multiple(a, b, NULL);
    case FMU_RULE_AT_MOST: return a <= b;
    case FMU_RULE_LESS_THAN: return a < b;
    case FMU_RULE_EQUAL: return a == b;
    }
    return 0;
}

/* The rule's text with its args filled in (rules.render): %r fmu_repr, %d %.0f, %g %.6g. */
static void rule_text(const FmuRule *r, const double *v, char *why, size_t size) {
    size_t k = 0;
    int arg = 0;
    if (size == 0) return;
    for (const char *c = r->text; *c && k + 1 < size; c++) {
        char piece[48];
        if (*c != '%' || c[1] == '\0') {
            why[k++] = *c;
            continue;
        }
        c++;
        if (*c == '%' || arg >= r->n_args) {
            why[k++] = '%';
            continue;
        }
        double x = rule_value(&r->args[arg++], v);
        if (*c == 'r') fmu_repr(x, piece, sizeof piece);
        else snprintf(piece, sizeof piece, *c == 'd' ? "%.0f" : "%.6g", x);
        for (const char *p = piece; *p && k + 1 < size; p++) why[k++] = *p;
    }
    why[k] = '\0';
}

int fmu_check_rules(const FmuRule *rules, int n, const double *v, char *why, size_t why_size) {
    for (int i = 0; i < n; i++) {
        const FmuRule *r = &rules[i];
        if (r->when_vr >= 0 && (v[r->when_vr] == r->when_value) != (r->when_equal != 0))
            continue;
        if (!rule_holds(r, v)) {
            rule_text(r, v, why, why_size);
            return 1;
        }
    }
    return 0;
}
