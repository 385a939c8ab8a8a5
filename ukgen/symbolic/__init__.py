"""Stage 2, the maths: the model (formation expansion, constraint rows), the SymPy derivation of A, b, c and its checks, the CasADi lowering."""
