"""Offline studies: the world-model study (`wmstudy`, pixel dynamics from random-policy
episodes, its data in `wmdata`), the world models at other control intervals and through
missing frames (`wmtime`, its evaluation in `time_eval`, its report in `wmtime_report`), and
the paper's simulation experiments (`simstudy`, with its data and runs)."""
