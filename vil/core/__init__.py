"""Foundations every other layer may use: files and atomic writes (`io`), the composed configs (`config`),
devices, threads and processes (`runtime`), expected errors and the one-line reporting of them
(`errors`), start-up validation (`validate`), figures (`plots`) and the code's own shape (`codeshape`)."""
