# What every vil entry point's Hydra shares (each root config lists `- hydra: vil`; its own `hydra:`
# block adds where its runs go): the process stays in the directory it was started from (paths come
# from `paths`), and no `.hydra/` folder is written (each entry point records its resolved config).
job:
  chdir: false
output_subdir: null
