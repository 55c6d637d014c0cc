# Who may open connections to bikvil's pods. Everything else is denied:
# - the routers' Zenoh port (TLS with mutual authentication, 7447) only from bikvil's own pods: the services
#   and the other routers of the mesh; an operator's tools join through `kubectl port-forward` or a pod here;
# - ingest's HTTP API (8080, bearer token) from any client, so an Ingress or a port-forward can reach it;
# - nothing else listens: tracking, handpose, learner, controller and recorder accept no connection at all.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: default-deny-ingress
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil}
spec:
  podSelector: {}
  policyTypes: [Ingress]
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: router-from-bikvil
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil}
spec:
  podSelector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: router}
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector: {matchLabels: {app.kubernetes.io/part-of: bikvil}}
      ports:
        - {port: 7447, protocol: TCP}
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: ingest-http
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil}
spec:
  podSelector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: ingest}
  policyTypes: [Ingress]
  ingress:
    - ports:
        - {port: 8080, protocol: TCP}
