(define (domain rovers-lite)
 (:requirements :strips :typing)
 (:types waypoint sample)
 (:predicates (at ?w - waypoint) (link ?from ?to - waypoint) (sample-at ?s - sample ?w - waypoint)
              (have ?s - sample) (analysed ?s - sample))
 (:action navigate
  :parameters (?from ?to - waypoint)
  :precondition (and (at ?from) (link ?from ?to))
  :effect (and (at ?to) (not (at ?from))))
 (:action collect
  :parameters (?s - sample ?w - waypoint)
  :precondition (and (at ?w) (sample-at ?s ?w))
  :effect (and (have ?s) (not (sample-at ?s ?w))))
 (:action analyse
  :parameters (?s - sample)
  :precondition (have ?s)
  :effect (analysed ?s)))
