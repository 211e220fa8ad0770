# A search space for `stepper tune --space`: the paper's own 20 Hz speed filter, fixed;
# every other parameter of the default space is searched over its default range (the
# set's value /10 to x10 within its spec). The paper's gains trip at 20 Hz on the default
# plant (docs/results.md): this asks for gains that do not.
speed_filter.bandwidth_hz: 20
