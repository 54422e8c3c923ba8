backend: csv      # writes <run dir>/logs/<exp>/scalars/*.csv
