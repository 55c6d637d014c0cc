# kubectl apply -k deploy/k8s   (images: load bikvil/<service>:0.1.0 into each node or push to your registry)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - namespace.yaml
  - storage.yaml
  - router.yaml
  - ingest.yaml
  - tracking.yaml
  - handpose.yaml
  - learner.yaml
  - controller.yaml
  - recorder.yaml
  - networkpolicy.yaml
