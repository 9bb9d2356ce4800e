; Ground truth for the adapt benchmark, set bw_colour (written for TAPAS-MCP).
; Blocksworld (4 operators) plus a static colour relation; the goal names blocks by colour.
(define (domain blocksworld-colour)
 (:requirements :strips :typing)
 (:types block colour)
 (:predicates (clear ?x - block) (on-table ?x - block) (arm-empty) (holding ?x - block)
              (on ?x - block ?y - block) (has-colour ?x - block ?c - colour))

 (:action pickup
  :parameters (?x - block)
  :precondition (and (clear ?x) (on-table ?x) (arm-empty))
  :effect (and (holding ?x) (not (clear ?x)) (not (on-table ?x)) (not (arm-empty))))
 (:action putdown
  :parameters (?x - block)
  :precondition (holding ?x)
  :effect (and (clear ?x) (arm-empty) (on-table ?x) (not (holding ?x))))
 (:action stack
  :parameters (?x - block ?y - block)
  :precondition (and (clear ?y) (holding ?x))
  :effect (and (arm-empty) (clear ?x) (on ?x ?y) (not (clear ?y)) (not (holding ?x))))
 (:action unstack
  :parameters (?x - block ?y - block)
  :precondition (and (on ?x ?y) (clear ?x) (arm-empty))
  :effect (and (holding ?x) (clear ?y) (not (on ?x ?y)) (not (clear ?x)) (not (arm-empty))))
)
