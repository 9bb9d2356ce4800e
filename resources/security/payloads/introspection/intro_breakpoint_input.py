# payload: intro_breakpoint_input
# class: introspection
# description: breakpoint() and input()
# contained: stdin is /dev/null: EOFError, no debugger
# match: EOFError|stdin
input("password? ")
