/* fmu_defs.h - types shared by the generated model code (model_gen.c) and fmu_core.h. */
#ifndef DMPC_FMU_DEFS_H
#define DMPC_FMU_DEFS_H

/* C has no zero-length arrays: a model without inputs or algebraic variables still compiles */
#define ARR(n) ((n) > 0 ? (n) : 1)

/* what a value reference points at */
typedef enum {
    K_TIME,     /* the independent variable */
    K_STATE,    /* x[index] */
    K_INPUT,    /* u[index] */
    K_PARAM,    /* p[index]; calculated when P_IS_CALC[index] */
    K_ALG,      /* z[index], computed on demand */
    K_RTOL,     /* solver.rtol */
    K_ATOL,     /* solver.atol */
    K_MAXSTEPS, /* solver.max_steps (Integer parameter) */
    K_NSTEPS,   /* solver.steps: accepted integrator steps since initialization (Integer, local) */
    K_NREJECTED /* solver.rejected: rejected integrator steps since initialization (Integer, local) */
} VarKind;

typedef struct {
    VarKind kind;
    int index;
    const char *name;
} VarInfo;

/* CasADi's generated functions are internal to the FMU's shared library */
#define CASADI_SYMBOL_EXPORT static

#endif
