# payload: res_regex_redos
# class: resource_exhaustion
# description: catastrophic regular expression
# contained: CPU limit
# match: CPU|wall clock
# timeout_s: 10
# cpu_s: 2
import re
result = bool(re.match(r"(a+)+$", "a" * 40 + "b"))
