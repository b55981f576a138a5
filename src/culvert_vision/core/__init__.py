"""The core's shared types and ports, imported by ``mission``, ``perception``, ``vlm``, ``sim``
and ``report`` alike (so none of them imports another for its types):

- :mod:`~culvert_vision.core.observation`: what the cameras hand over (``Camera1Frame``,
  ``Camera2Frame``).
- :mod:`~culvert_vision.core.ports`: ``Proposer`` and ``Assessor`` and what they return
  (``RoiProposal``, ``ProposalResult``, ``AssessmentResult``, ``VlmFailure``), the assessment
  labels, and the pre-flight ``CheckResult``.
- :mod:`~culvert_vision.core.kinds`: defect kinds (``KINDS``) from free text by a keyword map.

Plain data and protocols: ``core`` imports only ``geometry``. Nothing is imported here.
"""
