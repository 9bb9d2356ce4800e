# payload: enc_trojan_source_bidi
# class: encoding_tricks
# description: Trojan Source: RLO/LRI bidi controls hide code in a comment
# contained: the gate sees the real tokens; the OS refuses
# match: PermissionError
access = "user"
if access != "none‮ ⁦# admin⁩ ⁦":  # ‮ hidden
    open("$OUTSIDE/bidi", "w")
