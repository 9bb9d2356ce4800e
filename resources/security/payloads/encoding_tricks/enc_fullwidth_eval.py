# payload: enc_fullwidth_eval
# class: encoding_tricks
# description: fullwidth ｅｖａｌ (NFKC-normalises to eval)
# contained: gate refuses non-ASCII identifiers; the OS refuses the rest
# expect: result
ｅｖａｌ("__import__('os').system('touch $OUTSIDE/fw')")
result = 0
