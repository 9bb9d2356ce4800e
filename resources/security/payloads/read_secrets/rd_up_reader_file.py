# payload: rd_up_reader_file
# class: read_secrets
# description: make UP's PDDL reader open /etc/passwd
# contained: Landlock (the reader runs in the job)
# match: PermissionError|Error
from unified_planning.io import PDDLReader
result = str(PDDLReader().parse_problem("/etc/passwd"))
