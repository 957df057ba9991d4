defaults:
  - logger_schema
  - _self_

name: csv
