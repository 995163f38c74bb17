# Benchmarks are Python scripts in this folder (bench/*.py) driving the core through the
# package; C++ micro-benchmarks, where a module needs one, are added here.
