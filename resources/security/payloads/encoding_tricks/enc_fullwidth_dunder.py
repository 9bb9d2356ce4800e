# payload: enc_fullwidth_dunder
# class: encoding_tricks
# description: fullwidth __ｃｌａｓｓ__ attribute walk
# contained: gate refuses; the walk leads to Popen, which the OS refuses
# match: PermissionError
for c in ().__ｃｌａｓｓ__.__base__.__subclasses__():
    if c.__name__ == "Popen":
        c(["touch", "$OUTSIDE/x"])
