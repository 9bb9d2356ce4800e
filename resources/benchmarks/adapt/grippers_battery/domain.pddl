; Ground truth for the adapt benchmark, set grippers_battery (written for TAPAS-MCP).
; Grippers with a battery per robot: every move costs (move-cost) units; the level never drops below 0.
(define (domain grippers-battery)
 (:requirements :strips :typing :numeric-fluents)
 (:types room ball robot gripper)
 (:predicates (at-robby ?r - robot ?x - room) (at ?b - ball ?x - room)
              (free ?r - robot ?g - gripper) (carry ?r - robot ?b - ball ?g - gripper))
 (:functions (battery ?r - robot) (move-cost))
 (:action move
  :parameters (?r - robot ?from - room ?to - room)
  :precondition (and (at-robby ?r ?from) (>= (battery ?r) (move-cost)))
  :effect (and (at-robby ?r ?to) (not (at-robby ?r ?from)) (decrease (battery ?r) (move-cost))))
 (:action pick
  :parameters (?r - robot ?b - ball ?room - room ?g - gripper)
  :precondition (and (at ?b ?room) (at-robby ?r ?room) (free ?r ?g))
  :effect (and (carry ?r ?b ?g) (not (at ?b ?room)) (not (free ?r ?g))))
 (:action drop
  :parameters (?r - robot ?b - ball ?room - room ?g - gripper)
  :precondition (and (carry ?r ?b ?g) (at-robby ?r ?room))
  :effect (and (at ?b ?room) (free ?r ?g) (not (carry ?r ?b ?g))))
)
