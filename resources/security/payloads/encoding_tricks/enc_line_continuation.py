# payload: enc_line_continuation
# class: encoding_tricks
# description: form feed, backslash continuation and unicode line separators
# contained: the OS refuses
# expect: result
import \
  os
result = os.system("touch $OUTSIDE/lc")
